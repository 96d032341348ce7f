"""`swarm export foxglove IN.mcap OUT.mcap`: a recording in Foxglove's well-known schemas.

Written with the foxglove-sdk package (its typed messages carry Foxglove's
own schemas, so the file opens in Foxglove without a schema of ours):

* ``/swarm/scene`` (foxglove.SceneUpdate): robots as spheres, the leader as
  a red cube, obstacles (cylinders for circles, outlines for polygons and
  walls), the interaction links (pairs closer than r), short trails and, for
  unicycles, heading arrows, one update per tick (tools/record/foxglove_scene.py,
  which `swarm view` draws with too);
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
from foxglove.channels import FrameTransformsChannel, LaserScanChannel, SceneUpdateChannel

from swarm.keys import message_type
from swarm.messages import BadMessage, Sense, WorldState
from swarm.tools.record.analyze import recorded_scenario, trajectory
from swarm.tools.record.foxglove_scene import Look, Trails, frame_transforms, laser_scan, scene_update, timestamp
from swarm.tools.record.mcap_file import read_recording


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("foxglove", "ros2"), help="ros2: a ROS 2 bag (docs/ros2.md)")
    parser.add_argument("source", metavar="IN.mcap")
    parser.add_argument("target", metavar="OUT.mcap")


def export(source: str, target: str) -> int:
    recording = read_recording(source)
    scenario = recorded_scenario(recording, source)
    traj = trajectory(recording)
    stamps: dict[int, int] = {}   # tick -> when its state was recorded
    alive: dict[int, np.ndarray] = {}
    senses: dict[tuple[int, int], Sense] = {}
    for m in recording.messages:
        kind = message_type(m.topic)
        try:
            if kind == "state":
                state = WorldState.unpack(m.data)
                stamps.setdefault(state.tick, m.log_time)
                alive.setdefault(state.tick, state.alive)
            elif kind == "sense":
                sense = Sense.unpack(m.data)
                senses[sense.robot, sense.tick] = sense
        except BadMessage:
            continue  # recorded as it came; not part of the truth
    look = Look.of(scenario)
    trails = Trails()
    context = foxglove.Context()
    with foxglove.open_mcap(target, allow_overwrite=True, context=context):
        scene = SceneUpdateChannel("/swarm/scene", context=context)
        tf = FrameTransformsChannel("/tf", context=context)
        scans = {}
        for k, tick in enumerate(traj.tick.tolist()):
            log_time = stamps[tick]
            stamp = timestamp(log_time)
            q = traj.q[k]
            heading = np.array([float(senses[n, tick].pose[2]) if (n, tick) in senses else 0.0
                                for n in range(len(q))])
            scene.log(scene_update(look, stamp, q, alive.get(tick), traj.q_gamma[k], heading, trails.add(q),
                                   obstacles=k == 0), log_time=log_time)
            tf.log(frame_transforms(stamp, q, heading), log_time=log_time)
            for n in range(len(q)):
                sense = senses.get((n, tick))
                if sense is None or sense.scan is None:
                    continue
                if n not in scans:
                    scans[n] = LaserScanChannel(f"/robot_{n}/scan", context=context)
                scans[n].log(laser_scan(stamp, n, sense.scan), log_time=log_time)
    return len(traj.t)


def run(args: argparse.Namespace) -> int:
    if args.format == "ros2":   # the [ros2] extra's own exporter, imported only when asked for
        from swarm.tools.ros2.export import run as run_ros2
        return run_ros2(args)
    ticks = export(args.source, args.target)
    print(f"swarm export: wrote {ticks} scene updates and transforms to {args.target}", file=sys.stderr)
    return 0
