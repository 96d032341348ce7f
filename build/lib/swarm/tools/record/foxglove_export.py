"""`swarm export foxglove IN.mcap OUT.mcap`: a recording in Foxglove's well-known schemas.

Written with the foxglove-sdk package (its typed messages carry Foxglove's
own schemas, so the file opens in Foxglove without a schema of ours):

* ``/swarm/scene`` (foxglove.SceneUpdate): robots as spheres, the leader as
  a red cube, obstacles (cylinders for circles, outlines for polygons and
  walls) and the interaction links (pairs closer than r), one update per tick;
* ``/tf`` (foxglove.FrameTransforms): ``world`` -> ``robot_i`` per tick,
  rotated by the robot's heading;
* ``/robot_i/scan`` (foxglove.LaserScan) per robot, in frame ``robot_i``,
  for recordings made with laser sensing (ideal sensing has no scans).
"""

from __future__ import annotations

import argparse
import sys

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import FrameTransformsChannel, LaserScanChannel, SceneUpdateChannel

from swarm.keys import message_type
from swarm.messages import BadMessage, Sense, WorldState
from swarm.tools.record.analyze import recorded_scenario, trajectory
from swarm.tools.record.mcap_file import read_recording
from swarm.world.scenario import Circle, Polygon, Wall

ROBOT = fm.Color(r=0.12, g=0.47, b=0.71, a=1.0)
LEADER = fm.Color(r=0.84, g=0.15, b=0.16, a=1.0)
OBSTACLE = fm.Color(r=0.5, g=0.5, b=0.5, a=0.8)
LINK = fm.Color(r=0.12, g=0.47, b=0.71, a=0.5)
# Particles have no body; draw them this big so they can be seen (m).
PARTICLE_SIZE = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("foxglove",))
    parser.add_argument("source", metavar="IN.mcap")
    parser.add_argument("target", metavar="OUT.mcap")


def _pose(x: float, y: float, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=z),
                   orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _outline(points, closed: bool) -> fm.LinePrimitive:
    kind = fm.LinePrimitiveLineType.LineLoop if closed else fm.LinePrimitiveLineType.LineStrip
    return fm.LinePrimitive(type=kind, pose=_pose(0, 0), thickness=0.05, scale_invariant=False,
                            points=[fm.Point3(x=float(x), y=float(y), z=0.0) for x, y in points], color=OBSTACLE)


def obstacle_entity(scenario, stamp: fm.Timestamp) -> fm.SceneEntity:
    cylinders, lines = [], []
    for o in scenario.obstacles:
        if isinstance(o, Circle):
            d = 2 * o.radius
            cylinders.append(fm.CylinderPrimitive(pose=_pose(*o.center, 0.1), size=fm.Vector3(x=d, y=d, z=0.2),
                                                  bottom_scale=1.0, top_scale=1.0, color=OBSTACLE))
        elif isinstance(o, Polygon):
            lines.append(_outline(o.vertices, closed=True))
        elif isinstance(o, Wall):
            lines.append(_outline([o.start, o.end], closed=False))
    return fm.SceneEntity(timestamp=stamp, frame_id="world", id="obstacles", cylinders=cylinders, lines=lines)


def export(source: str, target: str) -> int:
    recording = read_recording(source)
    scenario = recorded_scenario(recording, source)
    traj = trajectory(recording)
    stamps: dict[int, int] = {}   # tick -> when its state was recorded
    senses: dict[tuple[int, int], Sense] = {}
    for m in recording.messages:
        kind = message_type(m.topic)
        try:
            if kind == "state":
                stamps.setdefault(WorldState.unpack(m.data).tick, m.log_time)
            elif kind == "sense":
                sense = Sense.unpack(m.data)
                senses[sense.robot, sense.tick] = sense
        except BadMessage:
            continue  # recorded as it came; not part of the truth
    size = max(2 * scenario.robots.radius, PARTICLE_SIZE)
    r = scenario.controller.gains.r
    context = foxglove.Context()
    with foxglove.open_mcap(target, allow_overwrite=True, context=context):
        scene = SceneUpdateChannel("/swarm/scene", context=context)
        tf = FrameTransformsChannel("/tf", context=context)
        scans = {}
        for k, tick in enumerate(traj.tick.tolist()):
            log_time = stamps[tick]
            stamp = fm.Timestamp(sec=log_time // 10**9, nsec=log_time % 10**9)
            q = traj.q[k]
            near = np.linalg.norm(q[:, None] - q[None], axis=2) < r
            i, j = np.nonzero(np.triu(near, 1))
            links = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=_pose(0, 0), thickness=0.02,
                                     scale_invariant=False, color=LINK,
                                     points=[fm.Point3(x=float(x), y=float(y), z=0.0)
                                             for a, b in zip(i, j) for x, y in (q[a], q[b])])
            entities = [
                fm.SceneEntity(timestamp=stamp, frame_id="world", id="robots",
                               spheres=[fm.SpherePrimitive(pose=_pose(x, y), size=fm.Vector3(x=size, y=size, z=size),
                                                           color=ROBOT) for x, y in q]),
                fm.SceneEntity(timestamp=stamp, frame_id="world", id="links", lines=[links]),
            ]
            if np.all(np.isfinite(traj.q_gamma[k])):
                entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="leader", cubes=[
                    fm.CubePrimitive(pose=_pose(*traj.q_gamma[k]), size=fm.Vector3(x=0.2, y=0.2, z=0.2),
                                     color=LEADER)]))
            if k == 0:
                entities.append(obstacle_entity(scenario, stamp))
            scene.log(fm.SceneUpdate(entities=entities), log_time=log_time)
            heading = [float(senses[n, tick].pose[2]) if (n, tick) in senses else 0.0 for n in range(len(q))]
            tf.log(fm.FrameTransforms(transforms=[
                fm.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=f"robot_{n}",
                                  translation=fm.Vector3(x=float(x), y=float(y), z=0.0),
                                  rotation=fm.Quaternion(x=0.0, y=0.0, z=float(np.sin(heading[n] / 2)),
                                                         w=float(np.cos(heading[n] / 2))))
                for n, (x, y) in enumerate(q)]), log_time=log_time)
            for n in range(len(q)):
                sense = senses.get((n, tick))
                if sense is None or sense.scan is None:
                    continue
                if n not in scans:
                    scans[n] = LaserScanChannel(f"/robot_{n}/scan", context=context)
                channel, scan = scans[n], sense.scan
                channel.log(fm.LaserScan(timestamp=stamp, frame_id=f"robot_{n}", pose=_pose(0, 0),
                                         start_angle=scan.start,
                                         end_angle=scan.start + (len(scan.ranges) - 1) * scan.increment,
                                         ranges=scan.ranges.astype(float).tolist(), intensities=[]),
                            log_time=log_time)
    return len(traj.t)


def run(args: argparse.Namespace) -> int:
    ticks = export(args.source, args.target)
    print(f"swarm export: wrote {ticks} scene updates and transforms to {args.target}", file=sys.stderr)
    return 0
