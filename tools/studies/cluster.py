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

from swarm.config import ConfigError
from swarm.tools.studies.sweep_run import Rows, Task, run_task

# How long to wait for the scheduler before giving up, s.
CONNECT_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class Cluster:
    address: str                  # tcp://HOST:8786 or tls://HOST:8786
    ca: str | None = None         # tls: the CA that signed the scheduler's and workers' certificates
    cert: str | None = None       # tls: this client's certificate …
    key: str | None = None        # … and its key

    def check(self) -> None:
        scheme = self.address.split("://", 1)[0] if "://" in self.address else ""
        if scheme not in ("tcp", "tls"):
            raise ConfigError(f"--scheduler {self.address[:200]!r}: expected tcp://HOST:PORT or tls://HOST:PORT")
        given = [v is not None for v in (self.ca, self.cert, self.key)]
        if scheme == "tls" and not all(given):
            raise ConfigError("--scheduler tls://…: needs --tls-ca, --tls-cert and --tls-key")
        if scheme == "tcp" and any(given):
            raise ConfigError("--tls-ca, --tls-cert, --tls-key: need a tls:// scheduler")


def task_key(fingerprint: str, task: Task) -> str:
    """A name for the task on the scheduler: the same trials have the same name."""
    digest = hashlib.sha256("\n".join(key for key, _ in task).encode()).hexdigest()[:16]
    return f"swarm-sweep-{fingerprint[:12]}-{digest}"


def run_cluster(cluster: Cluster, fingerprint: str, tasks: Sequence[Task], done: Callable[[Rows], None]) -> int:
    """Every task on the cluster; done(rows) as each finishes. Returns the workers seen at the start."""
    cluster.check()
    from dask.distributed import Client, Security, as_completed

    security = (Security(tls_ca_file=cluster.ca, tls_client_cert=cluster.cert, tls_client_key=cluster.key,
                         require_encryption=True) if cluster.ca else None)
    try:
        client = Client(cluster.address, security=security, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as e:
        raise ConfigError(f"--scheduler {cluster.address}: cannot connect: {e}") from None
    with client:
        workers = len(client.nthreads())
        futures = [client.submit(run_task, task, key=task_key(fingerprint, task), pure=False) for task in tasks]
        for future in as_completed(futures):
            done(future.result())
            future.release()
    return workers
