"""`swarm sweep --scheduler`: a real `dask scheduler` and two `dask worker` processes on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from processes import free_port, spawn, stop, swarm_command

from swarm.tools.run.children import port_taken
from swarm.tools.studies.sweep_store import LOG

TRIALS = 16
SWEEP = """
[sweep]
base = "diamond"
seeds = 4
batch = 1

[set]
world.duration = 30.0
obstacles.layout = "lattice"

[axes]
obstacles.gap = [1.2, 1.4]
robots.count = [4, 8]
"""


def _dask(*args: str) -> list[str]:
    return [sys.executable, "-m", "dask", *args]


def _keys(out: Path) -> list[str]:
    path = out / LOG
    lines = path.read_bytes().split(b"\n")[1:] if path.exists() else []
    return [json.loads(line)["key"] for line in lines if line.endswith(b"}")]


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[tuple[str, dict[str, subprocess.Popen]]]:
    port = free_port()
    procs = {"scheduler": spawn(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"),
                                log=tmp_path / "scheduler.log")}
    try:
        deadline = time.monotonic() + 60.0
        while not port_taken(port):
            assert procs["scheduler"].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler never listened"
            time.sleep(0.05)
        for name in ("w1", "w2"):
            procs[name] = spawn(_dask("worker", f"tcp://127.0.0.1:{port}", "--name", name, "--nthreads", "1",
                                      "--nworkers", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                      "--local-directory", str(tmp_path / name)), log=tmp_path / f"{name}.log")
        yield f"tcp://127.0.0.1:{port}", procs
    finally:
        stop(procs.values())


@pytest.fixture
def local(tmp_path: Path) -> tuple[Path, Path]:
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    out = tmp_path / "local"
    done = subprocess.run(swarm_command(["sweep", str(path), "--out", str(out), "--workers", "2", "--no-figures"]),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return path, out


def _wait_for_workers(address: str, count: int) -> None:
    from dask.distributed import Client
    with Client(address, timeout=60) as client:
        client.wait_for_workers(count, timeout=60)


@pytest.mark.integration
def test_a_sweep_on_the_cluster_equals_the_local_run_and_survives_a_killed_worker(tmp_path, cluster, local):
    address, procs = cluster
    path, local_out = local
    _wait_for_workers(address, 2)
    out = tmp_path / "cluster"
    done = subprocess.run(swarm_command(["sweep", str(path), "--out", str(out), "--scheduler", address,
                                         "--no-figures"]), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (out / "trials.csv").read_text() == (local_out / "trials.csv").read_text()

    killed = tmp_path / "killed"
    proc = spawn(swarm_command(["sweep", str(path), "--out", str(killed), "--scheduler", address, "--no-figures"]),
                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240.0
        while len(_keys(killed)) < 3:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no trials from the cluster"
            time.sleep(0.05)
        os.killpg(procs["w1"].pid, signal.SIGKILL)   # mid-task: its running trial is lost with it
        procs["w1"].wait(timeout=30)
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    finally:
        stop([proc])
    keys = _keys(killed)
    assert len(keys) == len(set(keys)) == TRIALS, "a trial lost or written twice"
    assert (killed / "trials.csv").read_text() == (local_out / "trials.csv").read_text()
    assert "Remove worker" in (tmp_path / "scheduler.log").read_text()   # the scheduler saw it die


def test_an_unreachable_scheduler_is_one_line(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    done = subprocess.run(swarm_command(["sweep", str(path), "--out", str(tmp_path / "o"), "--scheduler",
                                         f"tcp://127.0.0.1:{free_port()}", "--scheduler-timeout", "2"]),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("swarm sweep: error: --scheduler tcp://127.0.0.1:"), done.stderr
    assert "cannot connect" in done.stderr and not (tmp_path / "o").exists()


def _tls_files(folder: Path) -> dict[str, str]:
    """A CA and one certificate for 127.0.0.1 that every process of the test cluster uses
    (dask's processes are servers and clients both)."""
    import datetime as dt
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    now = dt.datetime.now(dt.UTC)

    def builder(subject: str, issuer: str, key) -> x509.CertificateBuilder:
        return (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
                .issuer_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, issuer)]))
                .public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(now - dt.timedelta(minutes=5)).not_valid_after(now + dt.timedelta(days=1)))

    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca = builder("test CA", "test CA", ca_key).add_extension(
        x509.BasicConstraints(ca=True, path_length=0), critical=True).sign(ca_key, hashes.SHA256())
    cert = (builder("127.0.0.1", "test CA", key)
            .add_extension(x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    files = {"ca": folder / "ca.pem", "cert": folder / "cert.pem", "key": folder / "key.pem"}
    files["ca"].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    files["cert"].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    files["key"].write_bytes(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                               serialization.NoEncryption()))
    return {name: str(path) for name, path in files.items()}


@pytest.mark.integration
def test_a_sweep_over_tls_equals_the_local_run(tmp_path, local):
    path, local_out = local
    tls = _tls_files(tmp_path)
    flags = ["--tls-ca-file", tls["ca"], "--tls-cert", tls["cert"], "--tls-key", tls["key"]]
    port = free_port()
    procs = [spawn(_dask("scheduler", "--protocol", "tls", "--host", "127.0.0.1", "--port", str(port),
                         "--no-dashboard", *flags), log=tmp_path / "scheduler.log")]
    try:
        procs.append(spawn(_dask("worker", f"tls://127.0.0.1:{port}", "--nthreads", "1", "--no-nanny",
                                 "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(tmp_path / "w"),
                                 *flags), log=tmp_path / "worker.log"))
        out = tmp_path / "tls"
        done = subprocess.run(swarm_command(["sweep", str(path), "--out", str(out), "--no-figures",
                                             "--scheduler", f"tls://127.0.0.1:{port}", "--scheduler-timeout", "60",
                                             "--tls-ca", tls["ca"], "--tls-cert", tls["cert"],
                                             "--tls-key", tls["key"]]),
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr + (tmp_path / "scheduler.log").read_text()[-2000:]
        assert (out / "trials.csv").read_text() == (local_out / "trials.csv").read_text()
        plain = subprocess.run(swarm_command(["sweep", str(path), "--out", str(tmp_path / "plain"),
                                              "--scheduler", f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "3"]),
                               capture_output=True, text=True, timeout=120)
        assert plain.returncode == 2 and "cannot connect" in plain.stderr, plain.stderr   # the cluster wants TLS
        assert plain.stderr.count("\n") == 1 and not (tmp_path / "plain").exists(), plain.stderr
    finally:
        stop(procs)
