"""Progress of long work on a stderr that is not a terminal: one line every 10 s."""

import io
import subprocess
import sys
import time

from swarm.tools.progress import Progress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_line_every_ten_seconds_and_one_at_the_end():
    out, clock = io.StringIO(), Clock()
    bar = Progress(1000, "tick", "sim", stream=out, clock=clock, terminal=False)
    for k in range(1000):
        clock.t = k * 0.1            # 100 s of work, a tick every 0.1 s
        bar.update()
    bar.postfix("min_dist=0.5m")
    clock.t = 100.0
    bar.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 9 + 1        # at 10, 20 … 90 s, and the end
    assert lines[0].startswith("sim: 101/1000 ticks (10%) after 10 s, about 90 s left")   # truth: 89.9 s
    assert lines[-1].startswith("sim: 1000/1000 ticks (100%) after 100 s") and "min_dist=0.5m" in lines[-1]
    assert "\r" not in out.getvalue()


def _first_eta(out: io.StringIO) -> float:
    line = out.getvalue().splitlines()[0]
    return float(line.split("about ")[1].split(" s left")[0])


# The first estimate of a steady rate is within this fraction of the truth: it is counted from the
# first unit done, so only the rounding of the printed seconds (and one unit's time) stands between.
FIRST_ETA_WITHIN = 0.02


def test_the_first_eta_leaves_the_start_up_out():
    """4 s of start-up (processes starting), then a tick every 0.1 s: the first line, at 10 s,
    says what is left at 10 ticks/s, not at the 6/s that counting from the clock's start gives."""
    out, clock = io.StringIO(), Clock()
    bar = Progress(1000, "tick", "up", stream=out, clock=clock, terminal=False)
    k = 0
    while not out.getvalue():
        clock.t = 4.0 + 0.1 * (k + 1)
        bar.set(k + 1)
        k += 1
    truth = 4.0 + 0.1 * 1000 - clock.t
    assert abs(_first_eta(out) - truth) <= FIRST_ETA_WITHIN * truth, (out.getvalue(), truth)


def test_the_first_eta_of_a_resumed_job_counts_only_what_it_ran():
    """A sweep resumed with 500 of 1000 trials done, a trial every 0.1 s after 3 s of start-up."""
    out, clock = io.StringIO(), Clock()
    bar = Progress(1000, "trial", "sweep", stream=out, clock=clock, terminal=False, initial=500)
    n = 500
    while not out.getvalue():
        n += 1
        clock.t = 3.0 + 0.1 * (n - 500)
        bar.set(n)
    truth = 0.1 * (1000 - n)
    assert abs(_first_eta(out) - truth) <= FIRST_ETA_WITHIN * truth, (out.getvalue(), truth)


def test_the_eta_of_a_pool_counts_from_its_start_not_its_first_results():
    """4 workers, 40 trials of 10 s each: the first four results arrive together at 10 s. Counted
    from the pool's start (begin()) the ETA is the truth, 90 s; counted from the first result it
    would take four trials for one's time."""
    out, clock = io.StringIO(), Clock()
    bar = Progress(40, "trial", "experiment", stream=out, clock=clock, terminal=False)
    clock.t = 2.0   # the study's own start-up
    bar.begin()
    clock.t = 12.0
    bar.update(4)
    assert bar.left_s() == 90.0
    clock.t = 22.0
    bar.update(4)
    assert bar.left_s() == 80.0


def test_steps_are_said_as_they_begin_and_the_end_once():
    """A bench of 4 runs of 30 s: each run's line at its start (n of 4 done, what it runs), the
    estimate from the second on, and a last line without the last run's name."""
    out, clock = io.StringIO(), Clock()
    with Progress(4, "run", "bench flood", stream=out, clock=clock, terminal=False) as bar:
        for k in range(4):
            clock.t = 30.0 * k
            bar.step(f"20 robots, flood {'on' if k % 2 else 'off'}")
            clock.t = 30.0 * (k + 1)
            bar.update()
    lines = out.getvalue().splitlines()
    assert lines[0] == "bench flood: 0/4 runs (0%) after 0 s; 20 robots, flood off"
    assert lines[1] == "bench flood: 1/4 runs (25%) after 30 s, about 90 s left; 20 robots, flood on"
    assert lines[-1] == "bench flood: 4/4 runs (100%) after 120 s"
    assert len(lines) == 5


def test_a_short_job_says_nothing():
    out, clock = io.StringIO(), Clock()
    bar = Progress(10, "trial", "lattice", stream=out, clock=clock, terminal=False)
    for k in range(10):
        clock.t = k
        bar.update()
    bar.close()
    assert out.getvalue() == ""


def test_sim_writes_no_bar_into_a_pipe():
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "free", "--duration", "2", "--json"],
                          capture_output=True, text=True, check=True)
    assert done.stderr == ""


def test_a_long_step_is_said_again_on_its_beat_and_not_after_the_end():
    """beat=S: a step still running after S s says so again (its own thread, on the real clock here)."""
    out = io.StringIO()
    bar = Progress(3, "run", "bench soak", stream=out, terminal=False, beat=0.05)
    bar.step("20 robots, a long run")
    deadline = time.monotonic() + 30.0
    while len(out.getvalue().splitlines()) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    lines = out.getvalue().splitlines()
    assert len(lines) >= 3 and all(line.startswith("bench soak: 0/3 runs (0%) after ") and
                                   line.endswith("; 20 robots, a long run") for line in lines), lines
    bar.update()   # the step is over: no beat until the next one
    bar.close()
    said = out.getvalue()
    assert said.splitlines()[-1].startswith("bench soak: 1/3 runs (33%) after ")
    time.sleep(0.2)
    assert out.getvalue() == said and bar.beating is None
