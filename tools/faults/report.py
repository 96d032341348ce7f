"""What a fault did to a run, from the world states and events an observer saw.

Pure: no I/O. Each fault is measured over its window, from its start to the
next fault's start (or the end of the run); a baseline row covers the time
before the first fault. Times are seconds after the world's first tick, on
the observer's clock.

* robots affected: robots the world stopped (no command for HOLD_TICKS + 1
  ticks), lost (liveliness gone, also counted in its states, since an
  observer cut off with the robots misses the events) or saw join again
  in the window;
* min distance: from a robot centre to any other body or obstacle, m;
* collisions: the world's collision events;
* recovery: from the fault's end until the velocity consensus is back for
  good (it then lasts to the end of the window, at least `hold` s): every
  robot that should be running (those alive before the fault, less a robot
  killed for good) is alive and within `tolerance` of their mean velocity.
  For the baseline: from t = 0, the swarm's first settling;
* lost after / rejoined after: the first "lost" event after the fault's
  start, the last "joined" after its end (s; None if none was seen);
* speed at end: the fastest running robot's speed at the window's end
  (after the leader is lost for good it shows whether the robots came to
  rest or drift);
* commands lost: robot-ticks in which a live robot's command did not reach
  the world in time (its sense or its command was lost, or late), from the
  world's per-robot counts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm.messages import Event, WorldState
from swarm.tools import markdown
from swarm.tools.faults.plan import Fault
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Scenario
from swarm.world.sensing import sense_ideal

# A gap in the observer's states longer than this breaks a consensus streak:
# nothing is known about it.
MAX_GAP_S = 0.5


@dataclass(frozen=True)
class Sample:
    t: float
    state: WorldState


@dataclass(frozen=True)
class Injected:
    """A fault as it was carried out: when it began and ended on the observer's clock."""
    fault: Fault | None  # None: the baseline before the first fault
    start: float
    end: float
    frames_dropped: int = 0


def report(samples: list[Sample], events: list[tuple[float, Event]], injected: list[Injected],
           run_end: float, scenario: Scenario, tolerance: float, hold: float) -> list[dict]:
    samples = sorted(samples, key=lambda s: s.t)
    obstacles = ObstacleArrays.from_scenario(scenario.obstacles)
    rows = []
    for k, item in enumerate(injected):
        until = injected[k + 1].start if k + 1 < len(injected) else run_end
        inside = [s for s in samples if item.start <= s.t < until]
        before = [s for s in samples if s.t < item.start]
        expected = _expected(before[-1].state.alive if before else None, scenario.robots.count, item.fault)
        window_events = [e for t, e in events if item.start <= t < until]
        recovery = _recovery([s for s in inside if s.t >= item.end], expected, tolerance, hold)
        rows.append({
            "fault": item.fault.describe() if item.fault else "none (baseline)",
            "at_s": round(item.start, 2),
            "end_s": round(item.end, 2),
            "robots_affected": sorted({e.robot for e in window_events if e.kind in ("stopped", "lost", "joined")}
                                      | _lost_robots(before[-1:] + inside)),
            "lost_after_s": _when(events, "lost", item.start, until),
            "rejoined_after_s": _when(events, "joined", item.end, until, pick=max),
            "min_distance": _min_distance(inside, scenario, obstacles),
            "collisions": sum(e.kind == "collision" for e in window_events),
            "recovery_s": None if recovery is None else round(recovery - item.end, 2),
            "commands_lost": _lost(before[-1:] + inside),
            "speed_end": _speed(inside[-1].state, expected) if inside else None,
            "frames_dropped": item.frames_dropped,
            "states_seen": len(inside),
        })
    return rows


def _when(events: list[tuple[float, Event]], kind: str, start: float, until: float,
          pick: Callable[[list[float]], float] = min) -> float | None:
    """pick (min or max) of the times of `kind` events in [start, until), less start."""
    times = [t for t, e in events if e.kind == kind and start <= t < until]
    return round(pick(times) - start, 2) if times else None


def _expected(alive_before: np.ndarray | None, robots: int, fault: Fault | None) -> np.ndarray:
    expected = np.ones(robots, bool) if alive_before is None else alive_before.astype(bool).copy()
    if fault is not None and fault.kind == "kill" and fault.restart_after is None and fault.robot is not None:
        expected[fault.robot] = False
    return expected


def _in_consensus(state: WorldState, expected: np.ndarray, tolerance: float) -> bool:
    if len(state.alive) != len(expected) or not np.all(state.alive.astype(bool)[expected]):
        return False
    p = state.p[expected]
    return len(p) == 0 or float(np.max(np.linalg.norm(p - p.mean(axis=0), axis=1))) < tolerance


def _recovery(samples: list[Sample], expected: np.ndarray, tolerance: float, hold: float) -> float | None:
    """When the consensus that lasts to the end of the window began, if it lasted `hold` s; else None."""
    streak, last = None, None
    for s in samples:
        if last is not None and s.t - last > MAX_GAP_S:
            streak = None
        last = s.t
        if not _in_consensus(s.state, expected, tolerance):
            streak = None
        elif streak is None:
            streak = s.t
    return streak if streak is not None and last is not None and last - streak >= hold else None


def _speed(state: WorldState, expected: np.ndarray) -> float | None:
    """The fastest running robot's speed (m/s), at the end of the window."""
    running = expected & state.alive.astype(bool) if len(state.alive) == len(expected) else expected[:0]
    return round(float(np.linalg.norm(state.p[running], axis=1).max()), 4) if running.any() else None


def _min_distance(samples: list[Sample], scenario: Scenario, obstacles: ObstacleArrays) -> float | None:
    radius, r = scenario.robots.radius, scenario.controller.gains.r
    best = np.inf
    for s in samples:
        distance = sense_ideal(s.state.q, radius, obstacles, r).distance
        if len(distance):
            best = min(best, float(distance.min()))
    return round(best, 3) if np.isfinite(best) else None


def _increments(samples: list[Sample], counts: Callable[[WorldState], np.ndarray | None]) -> np.ndarray:
    """Per-robot increments of a cumulative counter over consecutive samples
    (a restarted world counts from 0 again)."""
    total = np.zeros(len(samples[-1].state.q) if samples else 0, np.int64)
    def of(state: WorldState) -> np.ndarray:
        c = counts(state)
        return np.zeros(len(state.q), np.int64) if c is None else c.astype(np.int64)

    for a, b in zip(samples, samples[1:], strict=False):
        old, new = of(a.state), of(b.state)
        if len(old) != len(new) or len(new) != len(total):
            continue
        total += new if np.any(new < old) or b.state.tick < a.state.tick else new - old
    return total


def _lost(samples: list[Sample]) -> int:
    """Commands that did not arrive in time, from the world's per-robot late counts."""
    return int(_increments(samples, lambda s: s.late).sum())


def _lost_robots(samples: list[Sample]) -> set[int]:
    """Robots the world lost, from its per-robot loss counts (an observer
    cut off with them, as in a router restart, misses the events)."""
    return set(np.nonzero(_increments(samples, lambda s: s.losses))[0].tolist())


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    head = ("fault", "at (s)", "robots affected", "min distance (m)", "collisions",
            "recovery (s)", "commands lost", "frames dropped", "speed at end (m/s)")
    return markdown.table(head, ((
        r["fault"], f"{r['at_s']:.1f}", ", ".join(map(str, r["robots_affected"])) or "none",
        "-" if r["min_distance"] is None else f"{r['min_distance']:.3f}", r["collisions"],
        "not recovered" if r["recovery_s"] is None else f"{r['recovery_s']:.1f}", r["commands_lost"],
        r["frames_dropped"], "-" if r["speed_end"] is None else f"{r['speed_end']:.3f}") for r in rows))
