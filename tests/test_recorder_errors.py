"""The recorder on a disk that fills: it stops at the first write error, leaves a
readable file, says so in one line and exits 1 (real processes, a real write error)."""

import os
import resource
import signal
import subprocess
import sys
import time

import pytest
from processes import free_port

from swarm.keys import Keys
from swarm.tools.record.mcap_file import read_recording
from swarm.tools.run.children import wait_for_port
from swarm.transport import client_args, open_session

pytestmark = pytest.mark.integration
LIMIT = 256 * 1024


def _small_disk():
    """The file size limit a full disk imposes, with the signal that goes with it ignored,
    so that write() fails with an error as it does on a full disk."""
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


@pytest.fixture
def small_disk(request, tmp_path):
    """Where the recording goes and how its disk is small: a real 256 KiB tmpfs (root), or
    the file size limit of the recorder process."""
    if request.param == "tmpfs":
        mount = tmp_path / "disk"
        mount.mkdir()
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={LIMIT}", "tmpfs", str(mount)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
        yield mount / "full.mcap", None
        subprocess.run(["umount", "-l", str(mount)], capture_output=True)
    else:
        yield tmp_path / "full.mcap", _small_disk


@pytest.mark.parametrize("small_disk", ["tmpfs", "file size limit"], indirect=True)
def test_a_recorder_whose_disk_fills_stops_with_one_line_and_a_readable_file(small_disk):
    out, preexec = small_disk
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([sys.executable, "-m", "swarm.cli", "router", "--listen", endpoint],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    recorder = None
    try:
        assert wait_for_port(port, 20.0)
        recorder = subprocess.Popen([sys.executable, "-m", "swarm.cli", "record", "--out", str(out), "--connect",
                                     endpoint], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                    preexec_fn=preexec, start_new_session=True)
        keys = Keys()
        with open_session(client_args(endpoint)) as session:
            deadline = time.monotonic() + 30
            while not list(session.liveliness().get(keys.alive("recorder", "*"))):
                assert time.monotonic() < deadline, "the recorder never came up"
                time.sleep(0.1)
            for k in range(2000):   # 2000 x 4 KB that do not compress, far beyond the 256 KiB the disk holds
                session.put(keys.sense(k % 10), os.urandom(4000))
                if recorder.poll() is not None:
                    break
                time.sleep(0.001)
        code = recorder.wait(timeout=30)
        assert recorder.stderr is not None   # a pipe
        stderr = recorder.stderr.read()
    finally:
        for proc in (recorder, router):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    assert code == 1, stderr
    errors = [line for line in stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "full.mcap" in errors[0] and "Traceback" not in stderr, stderr
    recording = read_recording(out)
    assert not recording.complete and len(recording.messages) > 10
    assert out.stat().st_size <= LIMIT
