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
from scipy.spatial import cKDTree

from swarm.escape import EscapeState
from swarm.gamma import leader_state
from swarm.kinematics import saturate
from swarm.laws import LAWS, Seen
from swarm.limits import clip_to_bounds
from swarm.step import control_points, escaping_step, half_step, seen_in_scans
from swarm.world.engine import RunResult
from swarm.world.geometry import closest_on_disk
from swarm.world.lidar import LidarWorld
from swarm.world.metrics import PARTICLE_CONTACT, MetricsTracker
from swarm.world.model import WorldModel
from swarm.world.obstacles import ObstacleArrays
from swarm.world.raycast import Shapes, cast
from swarm.world.scenario import Polygon, Scenario, check_history

# Up to this many robots per trial the neighbours are found from every pair of
# the trial at once ((T, N, N) arrays); beyond, a KD-tree per trial costs less.
ALL_PAIRS_MAX = 64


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


@dataclasses.dataclass
class _Sensed:
    """The batch's detections, sorted by (owner row, object): owner (P,) row t*N + i;
    obj (P,) the object within the owner's trial (0..N-1 robots, N.. obstacles);
    points (P, 2) m; distance (P,) m; inside (P,) bool."""

    owner: np.ndarray
    obj: np.ndarray
    points: np.ndarray
    distance: np.ndarray
    inside: np.ndarray


class _Obstacles:
    """Every trial's obstacles stacked (T, M, ...): trials of a batch have the same kinds in the same order."""

    def __init__(self, arrays: list[ObstacleArrays]) -> None:
        first = arrays[0]
        self.count = first.count
        self.grouped = np.argsort(first.order)   # scenario column -> index in kind order (circles, walls, polygons)
        self.circle_centers = np.stack([a.circle_centers for a in arrays])   # (T, C, 2)
        self.circle_radii = np.stack([a.circle_radii for a in arrays])       # (T, C)
        self.wall_from = np.stack([a.wall_from for a in arrays])             # (T, W, 2)
        self.wall_to = np.stack([a.wall_to for a in arrays])
        self.polygons = np.stack([a.polygons for a in arrays])               # (T, G, V, 2)
        self.bound_centers = np.stack([a.bound_centers for a in arrays])     # (T, M, 2)
        self.bound_radii = np.stack([a.bound_radii for a in arrays])         # (T, M)

    def keep(self, rows: np.ndarray) -> None:
        for name in ("circle_centers", "circle_radii", "wall_from", "wall_to", "polygons", "bound_centers",
                     "bound_radii"):
            setattr(self, name, getattr(self, name)[rows])

    def near(self, q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
        """(flat row, obstacle column in scenario order) of the robots q (T, N, 2) within reach (m)
        of one of their own trial's obstacles' bounding circles, sorted. The closest point of an
        obstacle lies within its bounding circle, so no other pair can be closer than reach."""
        gx = q[:, :, None, 0] - self.bound_centers[:, None, :, 0]
        gy = q[:, :, None, 1] - self.bound_centers[:, None, :, 1]
        gx *= gx
        gy *= gy
        gx += gy
        trial, robot, column = np.nonzero(gx < (self.bound_radii[:, None] + reach) ** 2)
        return trial * q.shape[1] + robot, column

    def closest(self, q: np.ndarray, trial: np.ndarray, column: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ObstacleArrays.closest of each point q (K, 2) to one obstacle of its own trial (trial (K,)),
        column (K,) in scenario order: points (K, 2) and inside (K,)."""
        points, inside = np.empty((len(q), 2)), np.zeros(len(q), dtype=bool)
        grouped = self.grouped[column]
        circles, walls = self.circle_radii.shape[1], self.wall_from.shape[1]
        kind = np.nonzero(grouped < circles)[0]
        if len(kind):
            t, c = trial[kind], grouped[kind]
            centers, radii = self.circle_centers[t, c], self.circle_radii[t, c]
            points[kind] = closest_on_disk(q[kind], centers, radii)
            gap = q[kind] - centers
            inside[kind] = np.einsum("ki,ki->k", gap, gap) < radii ** 2
        kind = np.nonzero((grouped >= circles) & (grouped < circles + walls))[0]
        if len(kind):
            t, w = trial[kind], grouped[kind] - circles
            ends = self.wall_from[t, w][:, None], self.wall_to[t, w][:, None]
            points[kind] = _closest_on_segments(q[kind], *ends)[:, 0]
        kind = np.nonzero(grouped >= circles + walls)[0]
        if len(kind):
            t, g = trial[kind], grouped[kind] - circles - walls
            points[kind], inside[kind] = _closest_on_polygon(q[kind], self.polygons[t, g])
        return points, inside


def _closest_on_segments(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """world.geometry.closest_on_segments with every point's own segments: q (K, 2), a, b (K, M, 2) -> (K, M, 2)."""
    edge = b - a
    length2 = np.einsum("nmi,nmi->nm", edge, edge)
    rel = q[:, None, :] - a
    t = np.einsum("nmi,nmi->nm", rel, edge) / np.where(length2 > 0.0, length2, 1.0)
    t = np.clip(t, 0.0, 1.0)
    return a + t[..., None] * edge


def _closest_on_polygon(q: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """world.geometry.closest_on_polygons of every point q (K, 2) to its own polygon, vertices (K, V, 2):
    points (K, 2) and inside (K,)."""
    k, v, _ = vertices.shape
    a = vertices
    b = np.roll(vertices, -1, axis=1)
    candidates = _closest_on_segments(q, a, b)
    gap = candidates - q[:, None, :]
    best = np.argmin(np.einsum("kvi,kvi->kv", gap, gap), axis=1)
    points = candidates[np.arange(k), best]
    edge = b - a
    rel = q[:, None, :] - vertices
    cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
    return points, np.all(cross >= 0.0, axis=1)


def _pairs(q: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ordered pairs (row i, row j), i != j, of robots of the same trial closer than reach (m),
    sorted by (i, j), and |q_i - q_j|^2 of each (the bits of einsum's sum, x then y); q (T, N, 2).
    world.sensing.robot_pairs, trial by trial."""
    t, n, _ = q.shape
    if n <= ALL_PAIRS_MAX:
        x, y = q[:, :, 0], q[:, :, 1]
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        dx *= dx
        dy *= dy
        dx += dy
        close = dx < reach * reach
        close[:, np.arange(n), np.arange(n)] = False
        trial, i, j = np.nonzero(close)
        return trial * n + i, trial * n + j, dx[trial, i, j]
    rows_i, rows_j = [], []
    for k in range(t):
        pairs = cKDTree(q[k]).query_pairs(reach, output_type="ndarray").astype(np.int64)
        rows_i += [k * n + pairs[:, 0], k * n + pairs[:, 1]]
        rows_j += [k * n + pairs[:, 1], k * n + pairs[:, 0]]
    i, j = np.concatenate(rows_i), np.concatenate(rows_j)
    order = np.lexsort((j, i))
    i, j = i[order], j[order]
    flat = q.reshape(-1, 2)
    offset = flat[i] - flat[j]
    return i, j, np.einsum("ki,ki->k", offset, offset)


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
        self.obstacles = _Obstacles([w.obstacles for w in worlds])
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

    def sense(self) -> _Sensed:
        """world.sensing.sense_ideal of every trial at once (rows t*N + i)."""
        n, r, radius = self.n, self.r, self.radius
        flat = self.q.reshape(-1, 2)
        i, j, square = _pairs(self.q, r + radius)
        centre = np.sqrt(square)
        if radius > 0.0:
            points = closest_on_disk(flat[i], flat[j], np.full(len(j), radius))
            gap = points - flat[i]
            dist = np.sqrt(np.einsum("ki,ki->k", gap, gap))
        else:   # the gap to a particle is -offset: the same squares, the same distance
            points, dist = flat[j], centre
        keep = dist < r
        owner, obj, pts, dst, ins = i[keep], j[keep] % n, points[keep], dist[keep], (centre < radius)[keep]
        if self.obstacles.count:
            rows, cols = self.obstacles.near(self.q, r)
            closest, inside = self.obstacles.closest(flat[rows], rows // n, cols)
            gap = closest - flat[rows]
            odist = np.sqrt(np.einsum("ki,ki->k", gap, gap))
            seen = odist < r
            if seen.any():
                owner = np.concatenate([owner, rows[seen]])
                obj = np.concatenate([obj, n + cols[seen]])
                pts = np.concatenate([pts, closest[seen]])
                dst = np.concatenate([dst, odist[seen]])
                ins = np.concatenate([ins, inside[seen]])
                # both parts are sorted already: a stable sort merges them in one pass
                order = np.argsort(owner * (n + self.obstacles.count) + obj, kind="stable")
                owner, obj, pts, dst, ins = owner[order], obj[order], pts[order], dst[order], ins[order]
        return _Sensed(owner, obj, pts.reshape(-1, 2), dst, ins)

    def observe(self, sensed: _Sensed) -> None:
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

    def seen(self, sensed: _Sensed, q: np.ndarray, k: int) -> Seen:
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
        i, j, _ = _pairs(self.q, scanner.range_max + self.radius)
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

    def step(self, sensed: _Sensed, q_gamma: np.ndarray, p_gamma: np.ndarray, k: int) -> None:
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
        self.obstacles.keep(trials)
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
