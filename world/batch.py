"""Batched trials: T in-process runs of N robots stepped together (`swarm experiment --batch T`).

Every tick makes one neighbour query, one raycast, one law call and one
integration over all T*N robots, as VMAS steps a batch of environments in
one tensor; the per-call cost of numpy, which is the whole cost of a small
run (docs/benchmarks.md, "Engine"), is paid once per tick instead of T times.

Trials stay independent: robot rows are grouped by trial (row t*N + i is
robot i of trial t), a robot's neighbours are looked for among its own
trial's rows only, and its obstacles are its own trial's. Every per-robot
number is made by the same elementwise operations, in the same order, as
`simulate` makes it (swarm/law.py sums per robot in list order), so trial
i of a batch gives simulate(scenarios[i]): tests/test_batch.py checks it.

A batch steps trials that share everything a tick's arrays need to have
in common (``batch_key``): the drive, the law and its gains, sensing, the
escape layer, dt, the world's bounds, the leader, the swarm's size and the
shapes of the obstacle list; seeds, spawns, obstacle positions and
durations may differ. A trial leaves the batch at its own last tick.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Hashable, Sequence

import numpy as np

from swarm.escape import EscapeState
from swarm.gamma import leader_state
from swarm.kinematics import saturate
from swarm.laws import LAWS, Seen
from swarm.limits import clip_to_bounds
from swarm.step import control_points, escaping_step, half_step, seen_in_scans
from swarm.world.engine import RunResult
from swarm.world.lidar import LidarWorld
from swarm.world.metrics import PARTICLE_CONTACT, MetricsTracker
from swarm.world.model import WorldModel
from swarm.world.obstacles import ObstacleArrays
from swarm.world.raycast import Shapes, cast
from swarm.world.scenario import Polygon, Scenario, check_history
from swarm.world.sensing import Detections, close_pairs, sense_trials


def batch_key(scenario: Scenario) -> Hashable:
    """What the trials of one batch must share; two scenarios with equal keys step together."""
    robots = dataclasses.replace(scenario.robots, spawn_box=None, positions=(), min_spacing=0.0)
    shapes = tuple((type(o).__name__, len(o.vertices) if isinstance(o, Polygon) else 0) for o in scenario.obstacles)
    return (scenario.world.dt, scenario.world.bounds, scenario.leader, robots, scenario.controller,
            scenario.sensing, scenario.escape, shapes)


def simulate_batch(scenarios: Sequence[Scenario], *, paths: bool = True) -> list[RunResult]:
    """Run every scenario to its end, batched; result i equals simulate(scenarios[i]).

    Scenarios with the same ``batch_key`` step together, in the order given.
    paths=False keeps, of every tick's state, only the last (each array's
    single row is the final tick, as ``result.q[-1]`` reads it): what a study
    needs, in a fraction of the memory.
    """
    for scenario in scenarios:
        check_history(scenario.world, scenario.robots.count if paths else 0, scenario.path)
    groups: dict[Hashable, list[int]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(batch_key(scenario), []).append(i)
    results: list[RunResult | None] = [None] * len(scenarios)
    for members in groups.values():
        for i, result in zip(members, _Batch([scenarios[i] for i in members], paths).run(), strict=True):
            results[i] = result
    assert all(r is not None for r in results)
    return [r for r in results if r is not None]


def _stacked(arrays: list[ObstacleArrays]) -> ObstacleArrays:
    """Every trial's obstacles stacked (T, M, ...), as world.sensing.sense_trials takes them:
    trials of a batch have the same kinds in the same order (batch_key)."""
    first = arrays[0]
    return ObstacleArrays(**{f.name: first.order if f.name == "order"
                             else np.stack([getattr(a, f.name) for a in arrays])
                             for f in dataclasses.fields(ObstacleArrays)})


class _Batch:
    """The trials of one batch key, stepped together until the last has ended."""

    def __init__(self, scenarios: list[Scenario], paths: bool) -> None:
        worlds = [WorldModel(s) for s in scenarios]
        first = scenarios[0]
        self.scenarios, self.paths = scenarios, paths
        self.spec = first.robot_spec
        self.drive = worlds[0].drive
        self.dt = first.world.dt
        self.radius = first.robots.radius
        self.r = first.controller.gains.r
        self.n = first.robots.count
        self.identifies = LAWS[self.spec.law].neighbour_velocities
        self.rows = np.arange(len(scenarios))     # the scenario each trial of the arrays is
        self.ticks = np.array([s.world.ticks for s in scenarios])
        self.q = np.stack([w.q for w in worlds])               # (T, N, 2) body centres, m
        self.heading = np.stack([w.heading for w in worlds])   # (T, N) rad
        self.velocity = np.stack([w.p for w in worlds])        # (T, N, 2) the world's velocities, m/s
        self.p = self.velocity.copy()                          # each robot's own p_i, which it integrates
        self.obstacles = _stacked([w.obstacles for w in worlds])
        self.lidar = _Lidar([w.lidar for w in worlds if w.lidar is not None]) if worlds[0].lidar else None
        t = len(scenarios)
        self.escape = (EscapeState.initial(t * self.n, self.spec.escape) if self.spec.escape.enabled else None)
        self.escaping = np.zeros((t, self.n), dtype=np.int64)
        self.saturated = np.zeros((t, len(self.drive.saturation)), dtype=np.int64)
        # the metrics of every trial (world.metrics.MetricsTracker, kept as arrays)
        self.observed = np.zeros(t, dtype=np.int64)
        self.min_distance = np.full(t, np.inf)
        self.collisions = np.zeros(t, dtype=np.int64)
        self.contacts: set[tuple[int, int, int]] = set()    # (scenario, robot, object) touching now
        last = int(self.ticks.max())
        size = last + 1 if paths else 1
        self.q_out = np.empty((size, t, self.n, 2))
        self.p_out = np.empty((size, t, self.n, 2))
        self.qg_out = np.empty((size, 2))
        self.pg_out = np.empty((size, 2))
        self.results: list[RunResult | None] = [None] * t

    def run(self) -> list[RunResult]:
        leader = self.scenarios[0].leader
        k = 0
        while True:
            q_gamma, p_gamma = leader_state(leader, k * self.dt)
            if self.paths:
                self.q_out[k, self.rows], self.p_out[k, self.rows] = self.q, self.velocity
                self.qg_out[k], self.pg_out[k] = q_gamma, p_gamma
            sensed = self.sense()
            if k > 0:
                self.observe(sensed)
            ending = self.ticks == k
            for trial in np.nonzero(ending)[0]:
                self.finish(int(trial), q_gamma, p_gamma)
            if ending.all():
                break
            self.step(sensed, q_gamma, p_gamma, k)
            if ending.any():
                self.keep(~ending)
            k += 1
        return [r for r in self.results if r is not None]

    def sense(self) -> Detections:
        """world.sensing.sense_ideal of every trial at once (owner: row t*N + i)."""
        return sense_trials(self.q, self.radius, self.obstacles, self.r, stacked=True)

    def observe(self, sensed: Detections) -> None:
        """MetricsTracker.observe of every trial: the minimum distance and the contacts that began."""
        self.observed += 1
        trial = sensed.owner // self.n
        np.minimum.at(self.min_distance, trial, sensed.distance)
        touching = sensed.inside | (sensed.distance < max(self.radius, PARTICLE_CONTACT))
        contacts = set()
        if touching.any():
            scenario = self.rows[trial[touching]].tolist()
            robot = (sensed.owner[touching] % self.n).tolist()
            for s, a, b in zip(scenario, robot, sensed.obj[touching].tolist(), strict=True):
                # a robot pair is one contact, whichever of the two reports it
                contacts.add((s, min(a, b), max(a, b)) if b < self.n else (s, a, b))
        new = contacts - self.contacts
        if new:
            where = {int(s): t for t, s in enumerate(self.rows.tolist())}
            for s, _, _ in new:
                self.collisions[where[s]] += 1
        self.contacts = contacts

    def seen(self, sensed: Detections, q: np.ndarray, k: int) -> Seen:
        """Engine.seen of every trial: the true closest points, or each robot's beta points of its own scan."""
        if self.lidar is None:
            robot = np.where(sensed.obj < self.n, sensed.owner - sensed.owner % self.n + sensed.obj, -1)
            return Seen(sensed.owner, sensed.points, robot=robot if self.identifies else None)
        scanner = self.scenarios[0].sensing.scanner
        return seen_in_scans(self.spec, self.q.reshape(-1, 2), self.heading.reshape(-1), q, scanner.start,
                             scanner.increment, scanner.range_max, scanner.full_circle, self.scan(k))

    def scan(self, k: int) -> np.ndarray:
        """LidarWorld.scan of every trial at tick k: float32 ranges (T*N, beams), m."""
        assert self.lidar is not None
        lidar, n = self.lidar, self.n
        scanner = lidar.scanner
        flat, headings = self.q.reshape(-1, 2), self.heading.reshape(-1)
        i, j, _ = close_pairs(self.q, scanner.range_max + self.radius)
        ci, cj = _near_shapes(self.q, lidar.circle_center, lidar.circle_radius, scanner.range_max)
        si, sj = _near_shapes(self.q, lidar.seg_mid, lidar.seg_half, scanner.range_max)
        shapes = Shapes(disk_center=np.concatenate([flat, lidar.circle_center.reshape(-1, 2)]),
                        disk_radius=np.concatenate([np.full(len(flat), self.radius),
                                                    lidar.circle_radius.reshape(-1)]),
                        seg_a=lidar.seg_a.reshape(-1, 2), seg_b=lidar.seg_b.reshape(-1, 2))
        disks = (np.concatenate([i, ci]), np.concatenate([j, len(flat) + cj]))
        ranges = cast(flat, headings, scanner, shapes, disks, (si, sj))
        if lidar.noise_std > 0.0:
            # LidarWorld.scan's noise: each robot's own generator, seeded by its trial's seed, its index and the tick
            for row in range(len(flat)):
                noise = np.random.default_rng([int(lidar.seeds[row // n]), row % n, k]).normal(
                    0.0, lidar.noise_std, scanner.beams)
                hit = ranges[row] < scanner.range_max
                ranges[row] = np.where(hit, np.clip(ranges[row] + noise, scanner.range_min, scanner.range_max),
                                       ranges[row])
        return ranges.astype(np.float32)

    def step(self, sensed: Detections, q_gamma: np.ndarray, p_gamma: np.ndarray, k: int) -> None:
        """Engine.act and WorldModel.step of every trial: one law call, one integration."""
        t, n = len(self.rows), self.n
        centres, headings = self.q.reshape(-1, 2), self.heading.reshape(-1)
        q = control_points(self.spec, centres, headings)
        seen = self.seen(sensed, q, k)
        p = self.p.reshape(-1, 2)
        if self.escape is None:
            p, command = half_step(self.spec, q, headings, p, q_gamma, p_gamma, seen, self.dt)
        else:
            p, command, self.escape = escaping_step(self.spec, self.escape, q, headings, p, q_gamma, p_gamma, seen,
                                                    self.dt)
            self.escaping += self.escape.active.reshape(t, n)
        self.p = p.reshape(t, n, 2)
        motion = self.drive.move(centres, headings, command, self.dt, self.spec.limits.max_speed)
        if self.drive.saturation:
            # the unicycle's wheel limits, counted per trial (Motion.saturated only has the batch's total)
            _, v_hit, omega_hit = saturate(command, self.drive.v_max, self.drive.omega_max)  # type: ignore[attr-defined]
            hits = {"v": v_hit, "omega": omega_hit}
            for column, limit in enumerate(self.drive.saturation):
                self.saturated[:, column] += hits[limit].reshape(t, n).sum(axis=1)
        moved, _ = clip_to_bounds(motion.centres, self.spec.limits)
        self.q = moved.reshape(t, n, 2)
        self.heading = motion.headings.reshape(t, n)
        self.velocity = motion.velocities.reshape(t, n, 2)

    def finish(self, trial: int, q_gamma: np.ndarray, p_gamma: np.ndarray) -> None:
        """The RunResult of a trial at its last tick, as simulate() returns it."""
        ticks, dt, row = int(self.ticks[trial]), self.dt, int(self.rows[trial])
        tracker = MetricsTracker(self.n, self.radius)
        tracker.ticks, tracker.collisions = int(self.observed[trial]), int(self.collisions[trial])
        tracker.min_distance = float(self.min_distance[trial])
        q, velocity = self.q[trial], self.velocity[trial]
        metrics = tracker.summary(q, velocity, q_gamma, p_gamma)
        if self.drive.saturation:
            metrics["saturation"] = dict(zip(self.drive.saturation, self.saturated[trial].tolist(), strict=True))
        if self.paths:
            t = np.arange(ticks + 1) * dt
            q_out, p_out = self.q_out[:ticks + 1, row].copy(), self.p_out[:ticks + 1, row].copy()
            qg, pg = self.qg_out[:ticks + 1].copy(), self.pg_out[:ticks + 1].copy()
        else:
            t = np.array([ticks * dt])
            q_out, p_out, qg, pg = q[None].copy(), velocity[None].copy(), q_gamma[None].copy(), p_gamma[None].copy()
        escaping = self.escaping[trial].copy() if self.escape is not None else None
        self.results[row] = RunResult(t=t, q=q_out, p=p_out, q_gamma=qg, p_gamma=pg, metrics=metrics,
                                      escape_ticks=escaping)

    def keep(self, trials: np.ndarray) -> None:
        """Only these trials (T,) bool go on: every per-trial array loses the others' rows."""
        self.rows, self.ticks = self.rows[trials], self.ticks[trials]
        self.q, self.heading, self.velocity, self.p = (self.q[trials], self.heading[trials],
                                                       self.velocity[trials], self.p[trials])
        self.escaping, self.saturated = self.escaping[trials], self.saturated[trials]
        self.observed, self.min_distance, self.collisions = (self.observed[trials], self.min_distance[trials],
                                                             self.collisions[trials])
        self.obstacles = dataclasses.replace(self.obstacles, **{
            f.name: getattr(self.obstacles, f.name)[trials] for f in dataclasses.fields(ObstacleArrays)
            if f.name != "order"})
        if self.lidar is not None:
            self.lidar.keep(trials)
        if self.escape is not None:
            robots = np.repeat(trials, self.n)
            self.escape = EscapeState(*(getattr(self.escape, f.name)[robots]
                                        for f in dataclasses.fields(EscapeState)))


class _Lidar:
    """Every trial's LidarWorld shapes stacked (T, S, ...): the same counts in every trial of a batch."""

    def __init__(self, worlds: list[LidarWorld]) -> None:
        self.scanner, self.noise_std = worlds[0].scanner, worlds[0].noise_std
        self.seeds = np.array([w.seed for w in worlds])
        self.circle_center = np.stack([w.circle_center for w in worlds])   # (T, C, 2) m
        self.circle_radius = np.stack([w.circle_radius for w in worlds])   # (T, C) m
        self.seg_a = np.stack([w.seg_a for w in worlds])                   # (T, S, 2) m
        self.seg_b = np.stack([w.seg_b for w in worlds])
        self.seg_mid = np.stack([w.seg_mid for w in worlds])
        self.seg_half = np.stack([w.seg_half for w in worlds])             # (T, S) m

    def keep(self, rows: np.ndarray) -> None:
        for name in ("seeds", "circle_center", "circle_radius", "seg_a", "seg_b", "seg_mid", "seg_half"):
            setattr(self, name, getattr(self, name)[rows])


def _near_shapes(q: np.ndarray, centers: np.ndarray, reach: np.ndarray,
                 range_max: float) -> tuple[np.ndarray, np.ndarray]:
    """LidarWorld._near trial by trial: (robot row, shape index in the batch's flat list) of shapes
    (T, S, 2) with bounding radii (T, S) within range_max of robots q (T, N, 2)."""
    t, n, _ = q.shape
    s = centers.shape[1]
    if not s:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    gap = np.linalg.norm(q[:, :, None, :] - centers[:, None], axis=3)
    trial, robot, shape = np.nonzero(gap < reach[:, None] + range_max)
    return trial * n + robot, trial * s + shape
