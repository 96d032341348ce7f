"""A sweep's tasks on a Dask distributed cluster (`swarm sweep --scheduler ADDRESS`).

Imported only when --scheduler is given: dask is the `[cluster]` extra.
The client keeps the record: each finished task's rows come back here and
are written once, by trial key, so a task the scheduler runs again after a
worker died (its results were lost with it) is not written twice.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from swarm.config import ConfigError
from swarm.tools.studies.sweep_run import Rows, Task, run_task

# How long to wait for the scheduler before giving up, s (--scheduler-timeout).
CONNECT_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class Cluster:
    address: str                  # tcp://HOST:8786 or tls://HOST:8786
    ca: str | None = None         # tls: the CA that signed the scheduler's and workers' certificates
    cert: str | None = None       # tls: this client's certificate …
    key: str | None = None        # … and its key
    timeout: float = CONNECT_TIMEOUT_S

    def check(self) -> None:
        scheme = self.address.split("://", 1)[0] if "://" in self.address else ""
        if scheme not in ("tcp", "tls"):
            raise ConfigError(f"--scheduler {self.address[:200]!r}: expected tcp://HOST:PORT or tls://HOST:PORT")
        given = [v is not None for v in (self.ca, self.cert, self.key)]
        if scheme == "tls" and not all(given):
            raise ConfigError("--scheduler tls://…: needs --tls-ca, --tls-cert and --tls-key")
        if not 0.0 < self.timeout <= 3600.0:
            raise ConfigError(f"--scheduler-timeout: must be in (0, 3600] s, got {self.timeout}")
        if scheme == "tcp" and any(given):
            raise ConfigError("--tls-ca, --tls-cert, --tls-key: need a tls:// scheduler")


def task_key(fingerprint: str, task: Task) -> str:
    """A name for the task on the scheduler: the same trials have the same name."""
    digest = hashlib.sha256("\n".join(key for key, _ in task).encode()).hexdigest()[:16]
    return f"swarm-sweep-{fingerprint[:12]}-{digest}"


def connect(cluster: Cluster) -> Any:
    """A dask.distributed.Client of the scheduler (close it when done); ConfigError if there is none."""
    cluster.check()
    from dask.distributed import Client, Security

    security = (Security(tls_ca_file=cluster.ca, tls_client_cert=cluster.cert, tls_client_key=cluster.key,
                         require_encryption=True) if cluster.ca else None)
    try:
        return Client(cluster.address, security=security, timeout=cluster.timeout)
    except (OSError, TimeoutError) as e:
        raise ConfigError(f"--scheduler {cluster.address}: cannot connect: {e}") from None


def run_cluster(client: Any, fingerprint: str, tasks: Sequence[Task], done: Callable[[Rows], None]) -> None:
    """Every task on the client's cluster; done(rows) as each finishes, in the order they finish."""
    from dask.distributed import as_completed

    futures = [client.submit(run_task, task, key=task_key(fingerprint, task), pure=False) for task in tasks]
    for future in as_completed(futures):
        try:
            rows = future.result()
        except Exception as e:   # whatever a worker raised, or KilledWorker: one line, not a traceback
            raise ConfigError(f"--scheduler {client.scheduler.address}: a task failed on the cluster: "
                              f"{type(e).__name__}: {e} (does every worker have this version of "
                              "swarm-flocking[cluster]? the finished trials are kept: --resume)") from None
        done(rows)
        future.release()
