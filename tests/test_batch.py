"""Batched trials (world/batch.py) against their oracle, one simulate() per trial."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from swarm.escape import EscapeParams
from swarm.world.batch import batch_key, simulate_batch
from swarm.world.engine import RunResult, simulate
from swarm.world.geometry import closest_on_disk
from swarm.world.obstacles import ObstacleArrays
from swarm.world.scenario import Circle, Obstacle, Polygon, Scenario, Wall, load_scenario
from swarm.world.sensing import ALL_PAIRS_MAX, Detections, robot_pairs, sense_ideal

# Distances and errors may differ from simulate()'s in the last bits at most;
# in practice the batch reproduces them exactly.
TOLERANCE = 1e-9

# Every kind of obstacle, just ahead of the spawn box ([-4, 0] m in x), so the
# robots meet them within seconds.
MIX: tuple[Obstacle, ...] = (
    Circle(center=(1.2, 0.6), radius=0.35),
    Wall(start=(2.2, -1.2), end=(2.2, -0.3)),
    Polygon(vertices=((1.0, -1.0), (1.6, -1.0), (1.6, -0.5), (1.0, -0.5))),
)
# An escape layer that fires within a short run: stuck after 2 s far from γ
QUICK_ESCAPE = EscapeParams(enabled=True, window=2.0, far=0.5, progress=0.1, ramp=2.0, timeout=5.0)


def scenario(base: str, seed: int, duration: float, *, law: str | None = None, escape: bool = False,
             sensing: str | None = None, noise: float | None = None, count: int | None = None,
             obstacles: tuple[Obstacle, ...] = MIX) -> Scenario:
    s = load_scenario(base)
    robots = s.robots if count is None else dataclasses.replace(
        s.robots, count=count, spawn_box=((-12.0, -6.0), (0.0, 6.0)))
    sense = dataclasses.replace(s.sensing, mode=sensing or s.sensing.mode,
                                noise_std=s.sensing.noise_std if noise is None else noise)
    return dataclasses.replace(
        s, obstacles=obstacles, robots=robots, sensing=sense,
        world=dataclasses.replace(s.world, seed=seed, duration=duration),
        controller=dataclasses.replace(s.controller, law=law or s.controller.law),
        escape=dataclasses.replace(QUICK_ESCAPE, method=s.escape.method, dt=s.world.dt) if escape
        else dataclasses.replace(s.escape, enabled=False))


def assert_same(got: RunResult, want: RunResult) -> None:
    assert got.metrics.keys() == want.metrics.keys()
    for key, value in want.metrics.items():
        if isinstance(value, float):
            assert got.metrics[key] == pytest.approx(value, abs=TOLERANCE), key
        else:
            assert got.metrics[key] == value, key   # counts, saturation, and None where there is no number
    assert got.q.shape == want.q.shape and got.t.shape == want.t.shape
    for name in ("t", "q", "p", "q_gamma", "p_gamma"):
        assert np.max(np.abs(getattr(got, name) - getattr(want, name)), initial=0.0) <= TOLERANCE, name
    if want.escape_ticks is None:
        assert got.escape_ticks is None
    else:
        assert got.escape_ticks is not None and np.array_equal(got.escape_ticks, want.escape_ticks)


def sees_obstacles(s: Scenario, result: RunResult) -> bool:
    """Whether some robot came within r of an obstacle during the run."""
    q = result.q.reshape(-1, 2)
    points, _ = ObstacleArrays.from_scenario(s.obstacles).closest(q)
    return bool(np.min(np.linalg.norm(points - q[:, None, :], axis=2)) < s.controller.gains.r)


def check(scenarios: list[Scenario]) -> list[RunResult]:
    """Every trial of the batch equals its own simulate() run; returns simulate()'s results."""
    assert len({batch_key(s) for s in scenarios}) == 1, "one batch, not several"
    got = simulate_batch(scenarios)
    want = [simulate(s) for s in scenarios]
    for g, w in zip(got, want, strict=True):
        assert_same(g, w)
    return want


CASES: dict[str, tuple[str, dict[str, Any], tuple[int, ...], tuple[float, ...]]] = {
    # name: (base scenario, options, seeds, durations (s))
    "ideal point sakai, durations differ": ("diamond", {}, (0, 1, 2, 3, 4), (20.0, 12.0, 20.0, 25.0, 0.5)),
    "ideal point olfati-saber": ("diamond", {"law": "olfati-saber"}, (5, 6, 7), (20.0,) * 3),
    "ideal point sakai-projection, escape": ("diamond", {"law": "sakai-projection", "escape": True}, (0, 8),
                                             (30.0, 30.0)),
    "ideal point sakai, escape": ("pocket", {"escape": True}, (1, 2, 3), (30.0, 25.0, 30.0)),
    "laser point, noise": ("diamond_lidar", {"noise": 0.01}, (0, 1, 2), (4.0, 3.0, 4.0)),
    "laser unicycle, escape": ("kobuki_box", {"escape": True}, (0, 3), (15.0, 15.0)),
    "ideal unicycle": ("kobuki_box", {"sensing": "ideal"}, (4, 5, 6), (20.0, 20.0, 15.0)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_each_trial_of_a_batch_is_its_own_run(case: str) -> None:
    base, options, seeds, durations = CASES[case]
    scenarios = [scenario(base, seed, duration, **options) for seed, duration in zip(seeds, durations, strict=True)]
    want = check(scenarios)
    # the robots come within sensing range of the obstacles: not a comparison of free flight alone
    assert any(sees_obstacles(s, w) for s, w in zip(scenarios, want, strict=True))
    if options.get("escape"):
        assert any(w.escape_ticks is not None and w.escape_ticks.sum() > 0 for w in want), "no robot escaped"


def test_large_swarms_find_their_neighbours_by_kd_tree() -> None:
    n = ALL_PAIRS_MAX + 6
    check([scenario("diamond", seed, 3.0, count=n) for seed in (0, 1)])


def test_a_trial_does_not_see_its_batch_mates() -> None:
    alone = scenario("diamond", 3, 20.0)
    want = simulate(alone)
    # a mate with the same seed has its robots at this trial's very positions; another has an obstacle
    # where this trial's first robot starts, and its own robots elsewhere
    twin = alone
    x, y = want.q[0, 0]
    blocking = (Circle(center=(float(x), float(y)), radius=0.5), *MIX[1:])
    in_the_way = scenario("diamond", 9, 20.0, obstacles=blocking)
    for mates in ([twin], [in_the_way], [in_the_way, twin, in_the_way]):
        got = simulate_batch([*mates[:1], alone, *mates[1:]])[1]
        assert_same(got, want)
        assert got.metrics == want.metrics


def test_trials_of_different_kinds_are_batched_apart() -> None:
    mixed = [scenario("diamond", 0, 5.0), scenario("diamond", 0, 5.0, count=5), scenario("kobuki_box", 1, 5.0),
             scenario("diamond", 2, 5.0, law="olfati-saber")]
    assert len({batch_key(s) for s in mixed}) == len(mixed)
    for got, s in zip(simulate_batch(mixed), mixed, strict=True):
        assert_same(got, simulate(s))


def test_without_paths_only_the_last_state_is_kept() -> None:
    scenarios = [scenario("diamond", seed, 10.0) for seed in (0, 1)]
    for short, full in zip(simulate_batch(scenarios, paths=False), simulate_batch(scenarios), strict=True):
        assert short.q.shape == (1, 20, 2) and short.t.tolist() == [full.t[-1]]
        for name in ("q", "p", "q_gamma", "p_gamma"):
            assert np.array_equal(getattr(short, name)[0], getattr(full, name)[-1])
        assert short.metrics == full.metrics


def twin_sense(q: np.ndarray, radius: float, obstacles: ObstacleArrays, r: float) -> Detections:
    """sense_ideal the obvious way: a KD-tree's pairs, every obstacle of every robot near one, one sort."""
    n = len(q)
    i, j = robot_pairs(q, r + radius)
    centre = np.linalg.norm(q[i] - q[j], axis=1)
    points = closest_on_disk(q[i], q[j], np.full(len(j), radius)) if radius > 0.0 else q[j]
    dist = np.linalg.norm(points - q[i], axis=1)
    keep = dist < r
    parts = [(i[keep], j[keep], points[keep], dist[keep], (centre < radius)[keep])]
    near = obstacles.near(q, r)
    if len(near):
        closest, inside = obstacles.closest(q[near])
        odist = np.linalg.norm(closest - q[near][:, None, :], axis=2)
        local, cols = np.nonzero(odist < r)
        parts.append((near[local], n + cols, closest[local, cols], odist[local, cols], inside[local, cols]))
    owner, obj, points, dist, inside = (np.concatenate(x) for x in zip(*parts, strict=True))
    order = np.lexsort((obj, owner))
    return Detections(owner[order], obj[order], points[order].reshape(-1, 2), dist[order], inside[order])


@pytest.mark.parametrize("n", [1, 7, 30, ALL_PAIRS_MAX + 20])
@pytest.mark.parametrize("radius", [0.0, 0.2])
def test_sensing_finds_what_the_obvious_twin_finds(n: int, radius: float) -> None:
    rng = np.random.default_rng(n)
    obstacles = ObstacleArrays.from_scenario(MIX)
    seen_obstacles = 0
    for _ in range(10):
        q = rng.uniform((0.0, -2.0), (3.0, 1.5), (n, 2)) * max(1.0, np.sqrt(n / 7))
        got, want = sense_ideal(q, radius, obstacles, 1.0), twin_sense(q, radius, obstacles, 1.0)
        for name in ("owner", "obj", "inside"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
        assert np.allclose(got.points, want.points, rtol=0.0, atol=1e-12)
        assert np.allclose(got.distance, want.distance, rtol=0.0, atol=1e-12)
        seen_obstacles += int((want.obj >= n).sum())
    assert seen_obstacles > 0
