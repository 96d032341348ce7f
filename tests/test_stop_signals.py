"""A process's stop flag when a signal arrives inside an earlier one's handling: a
handler that took the event's lock hung a world on its way out (a second SIGTERM
arrived while the first one's Event.set held that lock, which is not reentrant)."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration

SIGNALLED_UNDER_THE_LOCK = """
import os, signal
from swarm.transport import StopFlag
stop = StopFlag()
with stop.event._cond:   # held, as inside an earlier handler's Event.set
    os.kill(os.getpid(), signal.SIGTERM)   # its handler runs here, on this thread
    assert stop
assert stop.wait(30)   # set by the relay thread; the timeout bounds a hang, it is not a speed
print("stopped", flush=True)
"""


def test_a_sigterm_while_the_flags_lock_is_held_stops_the_process_instead_of_hanging_it():
    done = subprocess.run([sys.executable, "-c", SIGNALLED_UNDER_THE_LOCK], capture_output=True, text=True,
                          timeout=60)
    assert (done.returncode, done.stdout) == (0, "stopped\n"), done.stderr
