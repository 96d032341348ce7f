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


FORKED = """
import os, signal, time
from swarm.transport import StopFlag
stop = StopFlag()
child = os.fork()
if child == 0:   # a forked child that makes no StopFlag of its own: SIGTERM's default, not the parent's stop
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(30)
    os._exit(0)
_, status = os.waitpid(child, 0)
assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM, status
time.sleep(0.2)
assert not stop, "the child's SIGTERM stopped the parent"
os.kill(os.getpid(), signal.SIGTERM)
assert stop.wait(30)
print("parent stopped by its own signal only", flush=True)
"""

OFF_MAIN = """
import os, signal, threading
from swarm.transport import StopFlag
stop = StopFlag()
failed = []
def elsewhere():
    try:
        StopFlag()
    except ValueError:   # signal handlers are the main thread's
        failed.append(True)
thread = threading.Thread(target=elsewhere)
thread.start()
thread.join()
assert failed
os.kill(os.getpid(), signal.SIGTERM)
assert stop.wait(30), "a StopFlag refused off the main thread took the main thread's signals"
print("stopped", flush=True)
"""


@pytest.mark.parametrize("script, said", [(FORKED, "parent stopped by its own signal only\n"),
                                          (OFF_MAIN, "stopped\n")])
def test_a_forked_child_or_a_refused_flag_does_not_take_the_processs_signals(script, said):
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout) == (0, said), done.stderr
