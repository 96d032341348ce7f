"""`swarm export foxglove IN.mcap OUT.mcap` (or `IN.mcap ... DIR`): a recording in
Foxglove's well-known schemas; several recordings into a directory, one file each
under its own name.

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

from swarm.config import ConfigError
from swarm.keys import message_type
from swarm.messages import BadMessage, Sense
from swarm.tools.record.analyze import collect
from swarm.tools.record.foxglove_scene import Look, Trails, frame_transforms, laser_scan, scene_update, timestamp
from swarm.tools.record.mcap_file import Recording, stream_messages
from swarm.tools.run.preflight import export_targets, same_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("foxglove", "ros2"), help="ros2: a ROS 2 bag (docs/ros2.md)")
    parser.add_argument("sources", nargs="+", metavar="IN.mcap")
    parser.add_argument("target", metavar="OUT.mcap|DIR", help="the export; with several recordings, a directory")


def export(source: str, target: str) -> int:
    """Write target from source, streaming: a pass for the states (tools/record/analyze.py's
    bounded Collected), then one for the senses, whose scans are written as they come and
    whose headings are kept per robot-tick; then the scenes. Memory stays bounded whatever
    source holds."""
    if same_file(source, target):
        raise ConfigError(f"{target}: is the recording being read ({source}); write the export elsewhere")
    recording, scenario, collected = collect(source)
    traj = collected.trajectory()
    if len(traj.t) == 0:
        raise ConfigError(f"{source}: no world state was recorded")
    row = np.full(collected.span, -1, dtype=np.int64)   # tick -> index into traj
    row[traj.tick] = np.arange(len(traj.tick))
    heading = np.zeros((len(traj.tick), collected.robots))
    look = Look.of(scenario)
    trails = Trails()
    context = foxglove.Context()
    with foxglove.open_mcap(target, allow_overwrite=True, context=context):
        scene = SceneUpdateChannel("/swarm/scene", context=context)
        tf = FrameTransformsChannel("/tf", context=context)
        scans: dict[int, LaserScanChannel] = {}
        for m in stream_messages(source, Recording()):
            if message_type(m.topic) != "sense":
                continue
            try:
                sense = Sense.unpack(m.data)
            except BadMessage:
                continue  # recorded as it came; not part of the truth
            if not (0 <= sense.robot < collected.robots and 0 <= sense.tick < collected.span) or row[sense.tick] < 0:
                continue
            k, n = int(row[sense.tick]), sense.robot
            heading[k, n] = float(sense.pose[2])
            if sense.scan is not None:
                if n not in scans:
                    scans[n] = LaserScanChannel(f"/robot_{n}/scan", context=context)
                log_time = int(collected.stamp[sense.tick])
                scans[n].log(laser_scan(timestamp(log_time), n, sense.scan), log_time=log_time)
        for k, tick in enumerate(traj.tick.tolist()):
            log_time = int(collected.stamp[tick])
            stamp = timestamp(log_time)
            q = traj.q[k]
            scene.log(scene_update(look, stamp, q, collected.alive[tick], traj.q_gamma[k], heading[k], trails.add(q),
                                   obstacles=k == 0), log_time=log_time)
            tf.log(frame_transforms(stamp, q, heading[k]), log_time=log_time)
    return len(traj.t)


def run(args: argparse.Namespace) -> int:
    if args.format == "ros2":   # the [ros2] extra's own exporter, imported only when asked for
        from swarm.tools.ros2.export import run as run_ros2
        return run_ros2(args)
    for source, target in export_targets(args.sources, args.target):
        ticks = export(source, target)
        print(f"swarm export: wrote {ticks} scene updates and transforms to {target}", file=sys.stderr)
    return 0
