"""What a sweep's task runs, on this machine or on a Dask worker: a batch of trials.

Nothing here imports dask: a worker unpickles run_task by this module's
name, so a worker needs the package installed, not the cluster's client code.
"""

from __future__ import annotations

import multiprocessing
import signal
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from swarm.tools.studies.trial_metrics import trial_metrics
from swarm.world.batch import simulate_batch
from swarm.world.engine import RunResult, simulate
from swarm.world.scenario import Scenario

# A task: (trial key, scenario) pairs; its result: (trial key, metrics) pairs.
Task = Sequence[tuple[str, Scenario]]
Rows = list[tuple[str, dict[str, Any]]]
T = TypeVar("T")
R = TypeVar("R")


def run_batch(scenarios: Sequence[Scenario]) -> list[RunResult]:
    """Every scenario run to its end, stepped together (world/batch.py: each result is
    simulate()'s own), keeping only the final state the metrics read; the one place a
    sweep's trials are simulated. A batch of one is the single-trial engine."""
    if len(scenarios) == 1:
        return [simulate(scenarios[0])]
    return simulate_batch(scenarios, paths=False)


def run_task(task: Task) -> Rows:
    """One task's trials, run as one batch, reduced to their metrics where they ran
    (a trial's trajectory is megabytes; its row is a few hundred bytes)."""
    results = run_batch([scenario for _, scenario in task])
    return [(key, trial_metrics(scenario, result)) for (key, scenario), result in zip(task, results, strict=True)]


def _ignore_sigint() -> None:
    # Ctrl-C on a terminal reaches the whole process group: the parent stops the
    # pool; a worker unwinding its own KeyboardInterrupt would only print tracebacks.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_local(tasks: Iterable[Task], workers: int, done: Callable[[Rows], None]) -> None:
    """Every task of a sweep, as pooled() runs them."""
    pooled(run_task, tasks, workers, done)


def pooled(run: Callable[[T], R], tasks: Iterable[T], workers: int, done: Callable[[R], None],
           chunksize: int = 1, start: str = "forkserver") -> None:
    """run(task) of every task, in a pool of this many processes (1: in this process);
    done(result) as each task finishes, in the order they finish. Ctrl-C (KeyboardInterrupt
    here; the workers ignore SIGINT) terminates the workers at once, the tasks they were
    running lost, and goes on up: done() has had every task that finished.

    start: multiprocessing's start method. forkserver (a sweep's): the pool's processes
    are not forks of a parent that may hold a tqdm thread. fork: they are this process's
    own children, reaped when the pool ends, so that getrusage(RUSAGE_CHILDREN) counts
    them (`swarm bench study`); a forkserver's workers are its children, not ours."""
    if workers <= 1:
        for task in tasks:
            done(run(task))
        return
    with multiprocessing.get_context(start).Pool(workers, initializer=_ignore_sigint) as pool:
        for result in pool.imap_unordered(run, tasks, chunksize):
            done(result)
