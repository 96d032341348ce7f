"""Foxglove messages of one tick, shared by `swarm export foxglove` (a file) and
`swarm view` (live): the scene, the frame transforms and a robot's laser scan.

Everything is in the world frame (m, rad) except a scan, which is in the
robot's frame ``robot_i`` (heading along +x).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from foxglove import messages as fm
from scipy.spatial import cKDTree

from swarm.drive import DRIVES
from swarm.law import LawParams
from swarm.messages import Scan
from swarm.world.scenario import Circle, Polygon, Scenario, Wall

ROBOT = fm.Color(r=0.12, g=0.47, b=0.71, a=1.0)
GONE = fm.Color(r=0.6, g=0.6, b=0.6, a=0.6)   # a robot whose process is not present
LEADER = fm.Color(r=0.84, g=0.15, b=0.16, a=1.0)
OBSTACLE = fm.Color(r=0.5, g=0.5, b=0.5, a=0.8)
LINK = fm.Color(r=0.12, g=0.47, b=0.71, a=0.5)
TRAIL = fm.Color(r=0.12, g=0.47, b=0.71, a=0.3)
HEADING = fm.Color(r=1.0, g=0.5, b=0.05, a=1.0)
# Particles have no body; draw them this big so they can be seen (m).
PARTICLE_SIZE = 0.1
# How many past positions a trail shows (at dt = 0.1 s, the last 3 s).
TRAIL_TICKS = 30
# The law's default interaction range, for a view without a scenario (m).
DEFAULT_R = LawParams().r


@dataclass(frozen=True)
class Look:
    """What a scenario says about drawing it: body size (m), interaction range r (m),
    whether robots have headings worth drawing (their drive's, e.g. unicycles), and the
    obstacles, built once."""

    size: float
    r: float
    headings: bool
    obstacles: tuple[fm.CylinderPrimitive | fm.LinePrimitive, ...] = ()

    @classmethod
    def of(cls, scenario: Scenario | None) -> Look:
        """A scenario's look; without one (a view not told the scenario): particles,
        links within the paper's r, no obstacles."""
        if scenario is None:
            return cls(PARTICLE_SIZE, DEFAULT_R, False)
        return cls(max(2 * scenario.robots.radius, PARTICLE_SIZE), scenario.controller.gains.r,
                   DRIVES[scenario.robots.model].heading, tuple(obstacle_primitives(scenario)))


def timestamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(sec=ns // 10**9, nsec=ns % 10**9)


def _pose(x: float, y: float, z: float = 0.0, heading: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=z), orientation=_yaw(heading))


def _yaw(heading: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=float(np.sin(heading / 2)), w=float(np.cos(heading / 2)))


def _points(xy: Iterable[Sequence[float]]) -> list[fm.Point3]:
    """xy: (M, 2) points in the world frame, m (an array's rows or (x, y) pairs)."""
    return [fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in xy]


def _outline(points: Iterable[Sequence[float]], closed: bool) -> fm.LinePrimitive:
    kind = fm.LinePrimitiveLineType.LineLoop if closed else fm.LinePrimitiveLineType.LineStrip
    return fm.LinePrimitive(type=kind, pose=_pose(0, 0), thickness=0.05, scale_invariant=False,
                            points=_points(points), color=OBSTACLE)


def obstacle_primitives(scenario: Scenario) -> list[fm.CylinderPrimitive | fm.LinePrimitive]:
    """Cylinders for circles, outlines for polygons and walls."""
    out: list[fm.CylinderPrimitive | fm.LinePrimitive] = []
    for o in scenario.obstacles:
        if isinstance(o, Circle):
            d = 2 * o.radius
            out.append(fm.CylinderPrimitive(pose=_pose(*o.center, 0.1), size=fm.Vector3(x=d, y=d, z=0.2),
                                            bottom_scale=1.0, top_scale=1.0, color=OBSTACLE))
        elif isinstance(o, Polygon):
            out.append(_outline(o.vertices, closed=True))
        elif isinstance(o, Wall):
            out.append(_outline([o.start, o.end], closed=False))
    return out


def links(q: np.ndarray, r: float) -> np.ndarray:
    """(M, 2) index pairs i < j of robots closer than r; q is (N, 2), m.
    A KD-tree, so a big swarm costs N log N, not N²."""
    if len(q) < 2:
        return np.empty((0, 2), np.intp)
    pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
    # query_pairs includes distance == r; the law's neighbours are strictly closer
    d = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1)
    return pairs[d < r]


class Trails:
    """The last TRAIL_TICKS positions of every robot; starts over when the number of robots changes."""

    def __init__(self, ticks: int = TRAIL_TICKS) -> None:
        self.past: deque[np.ndarray] = deque(maxlen=ticks)

    def add(self, q: np.ndarray) -> np.ndarray:
        """Append q (N, 2); the trail so far, (T, N, 2), oldest first."""
        if self.past and self.past[-1].shape != q.shape:
            self.past.clear()
        self.past.append(np.array(q, dtype=float))
        return np.stack(self.past)


def scene_update(look: Look, stamp: fm.Timestamp, q: np.ndarray, alive: np.ndarray | None = None,
                 q_gamma: np.ndarray | None = None, headings: np.ndarray | None = None,
                 trail: np.ndarray | None = None, obstacles: bool = True) -> fm.SceneUpdate:
    """One tick's scene in frame ``world``.

    q: (N, 2) body centres (m); alive: (N,) 1 where the robot's process is
    present (others drawn grey; None: all); q_gamma: (2,) the leader, or None
    (not known, or not finite); headings: (N,) rad, drawn as arrows where
    the drive has a heading (None: not known); trail: (T, N, 2) past positions, oldest first.
    """
    size = fm.Vector3(x=look.size, y=look.size, z=look.size)
    present = np.ones(len(q), bool) if alive is None else np.asarray(alive, bool)
    pairs = links(q, look.r)
    entities = [
        fm.SceneEntity(timestamp=stamp, frame_id="world", id="robots", spheres=[
            fm.SpherePrimitive(pose=_pose(x, y), size=size, color=ROBOT if up else GONE)
            for (x, y), up in zip(q.tolist(), present.tolist(), strict=True)]),
        fm.SceneEntity(timestamp=stamp, frame_id="world", id="links", lines=[
            fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=_pose(0, 0), thickness=0.02,
                             scale_invariant=False, color=LINK, points=_points(q[pairs.reshape(-1)]))]),
    ]
    if trail is not None and len(trail) > 1:
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="trails", lines=[
            fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(0, 0), thickness=0.01,
                             scale_invariant=False, color=TRAIL, points=_points(trail[:, n]))
            for n in range(trail.shape[1])]))
    if look.headings and headings is not None:
        length = max(look.size, 0.2)
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="headings", arrows=[
            fm.ArrowPrimitive(pose=_pose(x, y, 0.05, h), shaft_length=0.7 * length, shaft_diameter=0.02,
                              head_length=0.3 * length, head_diameter=0.06, color=HEADING)
            for (x, y), h in zip(q.tolist(), headings.tolist(), strict=True)]))
    if q_gamma is not None and np.all(np.isfinite(q_gamma)):
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="leader", cubes=[
            fm.CubePrimitive(pose=_pose(*q_gamma), size=fm.Vector3(x=0.2, y=0.2, z=0.2), color=LEADER)]))
    if obstacles and look.obstacles:
        entities.append(fm.SceneEntity(
            timestamp=stamp, frame_id="world", id="obstacles",
            cylinders=[o for o in look.obstacles if isinstance(o, fm.CylinderPrimitive)],
            lines=[o for o in look.obstacles if isinstance(o, fm.LinePrimitive)]))
    return fm.SceneUpdate(entities=entities)


def frame_transforms(stamp: fm.Timestamp, q: np.ndarray, headings: np.ndarray) -> fm.FrameTransforms:
    """``world`` -> ``robot_i`` for every robot: q (N, 2) m, headings (N,) rad."""
    return fm.FrameTransforms(transforms=[
        fm.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=f"robot_{n}",
                          translation=fm.Vector3(x=float(x), y=float(y), z=0.0), rotation=_yaw(h))
        for n, ((x, y), h) in enumerate(zip(q.tolist(), headings.tolist(), strict=True))])


def laser_scan(stamp: fm.Timestamp, robot: int, scan: Scan) -> fm.LaserScan:
    """A robot's scan in its own frame ``robot_{robot}``."""
    return fm.LaserScan(timestamp=stamp, frame_id=f"robot_{robot}", pose=_pose(0, 0), start_angle=scan.start,
                        end_angle=scan.start + (len(scan.ranges) - 1) * scan.increment,
                        ranges=scan.ranges.astype(float).tolist(), intensities=[])
