"""A small version of the paper's multi-obstacle study (Sec. VI, Fig. 8), and Ctrl-C on one."""

import os
import re
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from processes import alive, descendants, spawn, swarm_command

from swarm.tools.studies import experiment
from swarm.tools.studies.experiment import Study, Trial, batches, run_experiment, run_trials
from swarm.world.layouts import lattice, min_gap, random_layout


def _args(**kw):
    return Study(**{"name": "lattice", "deltas": (1.0, 2.0), "robots": (10,), "trials": 3, **kw})


def test_lattice_gaps_are_delta():
    for delta in (1.0, 1.4, 2.0):
        assert abs(min_gap(lattice(delta)) - delta) < 1e-9


def test_random_layouts_keep_their_gap():
    for seed in range(5):
        centres = random_layout(np.random.default_rng(seed), min_gap=1.4)
        assert len(centres) == 15 and min_gap(centres) >= 1.4


def test_wide_gaps_let_far_more_robots_through_than_narrow_ones():
    report = run_experiment(_args())
    by_delta = {r["delta"]: r for r in report["results"]}
    assert by_delta[2.0]["pass_rate_mean"] > by_delta[1.0]["pass_rate_mean"] + 0.5
    assert all(r["collisions"] == 0 for r in report["results"])


def test_same_seed_same_numbers_whatever_the_pool():
    one = run_experiment(_args(deltas=(1.4,), trials=2, workers=1))
    two = run_experiment(_args(deltas=(1.4,), trials=2, workers=2))
    assert one == two


def test_batched_rows_are_the_rows_of_one_trial_per_task():
    trials = [Trial("lattice", delta, n, seed, "sakai", 40.0, "diamond", escape)
              for delta in (1.0, 1.4) for n in (1, 10) for seed in (0, 1, 2) for escape in (None, "gain")]
    one = run_trials(trials, workers=1, batch=1)
    for workers in (1, 2):
        batched = run_trials(trials, workers=workers, batch=8)
        assert len(batched) == len(one)
        for a, b in zip(one, batched, strict=True):
            assert a.keys() == b.keys()
            for key, value in a.items():
                if isinstance(value, float):
                    assert abs(b[key] - value) <= 1e-9, key
                else:
                    assert b[key] == value, key


def test_batches_keep_one_swarm_size_and_every_worker_busy():
    trials = [Trial("lattice", 1.4, n, seed, "sakai", 1.0, "diamond") for n in (1, 20) for seed in range(10)]
    groups = batches(trials, size=8, workers=2)
    assert sorted(i for g in groups for i in g) == list(range(len(trials)))
    assert all(len({trials[i].robots for i in g}) == 1 and len(g) <= 8 for g in groups)
    assert max(len(g) for g in batches(trials[:6], size=64, workers=2)) == 3


def test_an_interrupted_study_reports_exactly_the_trials_that_finished(monkeypatch):
    """Ctrl-C (here a KeyboardInterrupt as the 18th trial starts: where, not when) in a one-worker
    study of one cell: the partial report is the report of a study of just the trials that had
    finished (seeds 0..16)."""
    run_part, calls = experiment._run_part, []

    def interrupted_at_the_18th(part):
        calls.append(part)
        if len(calls) == 18:
            raise KeyboardInterrupt
        return run_part(part)

    monkeypatch.setattr(experiment, "_run_part", interrupted_at_the_18th)
    report = run_experiment(_args(deltas=(1.4,), trials=40, duration=60.0, batch=1))
    monkeypatch.undo()
    assert report.pop("partial") == {"trials": 17, "of": 40}
    assert report == run_experiment(_args(deltas=(1.4,), trials=17, duration=60.0, batch=1))


@pytest.mark.parametrize("args, says", [
    (["--duration", "inf"], "runs every trial to its end"), (["--duration", "0"], "world.duration: must be positive"),
    (["--duration", "nan"], "world.duration: must be finite"), (["--duration", "0.05"], "not a whole number of dt"),
    (["--robots", "0"], "robots.count: must be at least 1"), (["--trials", "0"], "must be at least 1"),
    (["--delta", "-1"], "obstacles.gap: must be positive"), (["--seed", "-1"], "world.seed: must be at least 0"),
    (["--workers", "0"], "must be at least 1")])
def test_a_bad_number_is_one_line_before_any_trial(args, says):
    """Each was a traceback, a hang (--duration -1), or a study run with another number (--duration 0 ran
    the paper's 300 s); --duration inf spoke of --out, which experiment has not."""
    done = subprocess.run(swarm_command(["experiment", "lattice", "--trials", "1", "--robots", "1", *args]),
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert says in done.stderr and "--out" not in done.stderr and done.stdout == "", done.stderr


# A study long enough to be cut: 60 trials of 10 robots over the paper's 300 s, one per pool task.
STUDY = ["experiment", "lattice", "--delta", "1.4", "--robots", "10", "--trials", "60", "--workers", "2",
         "--batch", "1"]


@pytest.mark.integration
@pytest.mark.parametrize("to", ["process", "group"])
def test_ctrl_c_stops_the_pool_and_prints_the_finished_trials_as_a_partial_table(to):
    """SIGINT once a progress line says trials are done (to the study alone, or to its whole
    process group as a terminal's Ctrl-C): exit 130, the table of the trials finished so far
    marked partial, and none of the pool's processes left."""
    proc = spawn(swarm_command(STUDY), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stderr is not None   # both piped
    stdout, stderr = proc.stdout, proc.stderr
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(stderr.readline, "")), daemon=True)
    reader.start()
    try:
        deadline, seen = time.monotonic() + 240.0, 0
        while not seen:
            assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
            seen = max((int(m[1]) for line in list(lines) if (m := re.match(r"lattice: (\d+)/60 trials", line))),
                       default=0)
            time.sleep(0.05)
        pool = descendants(proc.pid)
        assert pool, "the study has no pool"
        if to == "group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130   # a generous bound: seconds, on a loaded machine
        out = stdout.read()
        reader.join(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = "".join(lines)
    assert "Traceback" not in err, err
    cut = re.search(r"^partial: (\d+) of 60 trials finished \(interrupted\)$", out, re.MULTILINE)
    assert cut, out
    finished = int(cut[1])
    assert seen <= finished < 60
    assert f"interrupted: {finished} of 60 trials finished" in err
    row = re.search(r"^\| 1\.4 \| 10 \| (\d+) \| (\d\.\d\d) ± ", out, re.MULTILINE)
    assert row and int(row[1]) == finished, out
    deadline = time.monotonic() + 30.0   # the forkserver leaves once its parent has gone
    while any(alive(p) for p in pool) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in pool if alive(p)], "orphaned pool processes"
