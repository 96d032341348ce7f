"""`swarm analyze FILE.mcap [--json] [--plots DIR]`: what a recording says.

The metrics object (docs/contract.md) is recomputed from the recorded
world states with the scenario kept in the file's metadata, by the same
code the world uses, so a recorded lockstep run gives exactly the metrics
`swarm up --json` printed. Also: the Hamiltonian over time, message counts
per channel, gaps (ticks a robot's sense or command is missing), the
sense-to-command latency, and how much of a damaged file was recovered.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm.config import ConfigError
from swarm.drive import Drive
from swarm.keys import message_type
from swarm.messages import MESSAGES, BadMessage, Command, Leader, Sense, WorldState
from swarm.tools.record.mcap_file import Recording, read_recording
from swarm.world.engine import hamiltonian_of
from swarm.world.model import WorldModel
from swarm.world.scenario import Scenario, scenario_from_text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="FILE.mcap")
    parser.add_argument("--json", action="store_true", help="print the analysis as one JSON object")
    parser.add_argument("--plots", metavar="DIR", help="write Fig. 4, 5, 6 and 10 style PNGs here")


@dataclass
class Trajectory:
    """The recorded truth, one row per recorded state in tick order: tick (T,),
    t (T,) s, q, p (T, N, 2), q_gamma, p_gamma (T, 2) (NaN where no leader
    message of that tick was recorded)."""

    tick: np.ndarray
    t: np.ndarray
    q: np.ndarray
    p: np.ndarray
    q_gamma: np.ndarray
    p_gamma: np.ndarray


def decode_all(recording, kind, cls) -> list:
    out = []
    for m in recording.messages:
        if message_type(m.topic) == kind:
            try:
                out.append(cls.unpack(m.data))
            except BadMessage:
                pass  # recorded as it came; not part of the truth
    return out


def undecodable(recording) -> dict[str, dict[str, int]]:
    """Recorded messages that a receiver would drop, by type and reason (the
    recorder keeps what was on the wire, garbage included)."""
    bad: dict[str, Counter] = defaultdict(Counter)
    for m in recording.messages:
        kind = message_type(m.topic)
        if kind is None:
            continue
        try:
            MESSAGES[kind].unpack(m.data)
        except BadMessage as e:
            bad[kind][e.reason] += 1
    return {kind: dict(reasons) for kind, reasons in sorted(bad.items())}


def trajectory(recording) -> Trajectory:
    states = {s.tick: s for s in decode_all(recording, "state", WorldState)}
    leaders = {m.tick: m for m in decode_all(recording, "leader", Leader)}
    ticks = sorted(states)
    nan2 = np.full(2, np.nan)
    return Trajectory(tick=np.array(ticks, dtype=np.int64), t=np.array([states[k].time for k in ticks]),
                      q=np.array([states[k].q for k in ticks]), p=np.array([states[k].p for k in ticks]),
                      q_gamma=np.array([leaders[k].q if k in leaders else nan2 for k in ticks]),
                      p_gamma=np.array([leaders[k].p if k in leaders else nan2 for k in ticks]))


def saturation(recording, drive: Drive, ticks: int) -> dict[str, int]:
    """Robot-ticks whose command the drive's own limits clipped (a unicycle's wheel limits):
    the first recorded command of each robot for each tick that moved robots (0 … ticks - 1)."""
    first: dict[tuple[int, int], np.ndarray] = {}
    for c in decode_all(recording, "cmd", Command):
        if c.tick < ticks:
            first.setdefault((c.robot, c.tick), c.velocity)
    return drive.clipped(np.array(list(first.values())).reshape(-1, 2))


def replay_metrics(scenario: Scenario, traj: Trajectory, recording=None) -> tuple[dict, np.ndarray, np.ndarray]:
    """Metrics, the Hamiltonian (T,) and the per-tick minimum distance (T,) of a trajectory
    (and, for a drive with limits of its own, the saturation counts of the recording's commands)."""
    world = WorldModel(scenario)
    hamiltonian = np.empty(len(traj.t))
    closest = np.full(len(traj.t), np.nan)
    for k in range(len(traj.t)):
        world.q, world.p, world.tick = traj.q[k], traj.p[k], int(traj.tick[k])
        det = world.sense()
        world.observe(det)
        if len(det.distance):
            closest[k] = det.distance.min()
        hamiltonian[k] = hamiltonian_of(scenario, traj.q[k], traj.p[k], traj.q_gamma[k], traj.p_gamma[k], det)
    # the final errors need gamma: take the last state whose leader message was recorded too
    # (a recording cut short may end on a state without one)
    led = np.nonzero(np.isfinite(traj.q_gamma[:, 0]))[0]
    last = led[-1] if len(led) else -1
    if world.drive.saturation and recording is not None:
        world.saturated = saturation(recording, world.drive, int(traj.tick[-1]))
    world.q, world.p = traj.q[last], traj.p[last]
    return world.summary(traj.q_gamma[last], traj.p_gamma[last]), hamiltonian, closest


def message_stats(recording, ticks: int, robots: int) -> dict:
    channels = Counter(m.topic for m in recording.messages)
    seen: dict[str, dict[int, set]] = {"sense": defaultdict(set), "cmd": defaultdict(set)}
    log_times: dict[str, list[int]] = defaultdict(list)
    latency = []
    for m in recording.messages:
        log_times[m.topic].append(m.log_time)
        kind = message_type(m.topic)
        if kind not in seen:
            continue
        try:
            message = (Sense if kind == "sense" else Command).unpack(m.data)
        except BadMessage:
            continue
        seen[kind][message.robot].add(message.tick)
        if kind == "cmd" and message.sense_stamp_ns:
            latency.append((message.stamp_ns - message.sense_stamp_ns) / 1e6)
    # Every state gets a sense message; the commands that move robots are
    # those of ticks 0 … T-1 (an answer to the last sense is never applied).
    expected = {"sense": set(range(ticks + 1)), "cmd": set(range(ticks))}
    missing = {kind: {str(r): len(expected[kind] - seen[kind][r]) for r in range(robots)
                      if expected[kind] - seen[kind][r]} for kind in seen}
    gaps = {topic: (max(np.diff(sorted(times))) / 1e6 if len(times) > 1 else 0.0)
            for topic, times in log_times.items()}
    lat = np.array(latency)
    return {"channels": dict(sorted(channels.items())), "missing_ticks": missing,
            "max_gap_ms": {k: float(v) for k, v in sorted(gaps.items())},
            "sense_to_command_ms": ({"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                     "count": len(lat)} if len(lat) else {})}


def recorded_scenario(recording: Recording, path: str | Path) -> Scenario:
    """The scenario that ran, as the recording's metadata keeps it."""
    text = recording.metadata.get("swarm", {}).get("scenario", "")
    if not text:
        raise ConfigError(f"{path}: the recording has no scenario in its swarm metadata "
                          "(it was not written by swarm record or swarm sim --record)")
    return scenario_from_text(text, f"{path}#metadata")


def analyze(path: str | Path, plots: Path | None = None) -> dict:
    recording = read_recording(path)
    report: dict = {"file": str(path), "complete": recording.complete, "messages": len(recording.messages)}
    if not recording.complete:
        report["recovered"] = {"messages": len(recording.messages), "stopped_by": recording.error or "end of file"}
    scenario = recorded_scenario(recording, path)
    traj = trajectory(recording)
    if len(traj.t) == 0:
        report["error"] = "no world state was recorded"
        return report
    metrics, hamiltonian, closest = replay_metrics(scenario, traj, recording)
    report["metrics"] = metrics
    known = hamiltonian[np.isfinite(hamiltonian)]  # H needs gamma: ticks without a leader have none
    rises = np.diff(hamiltonian)
    rises = rises[np.isfinite(rises)]
    report["hamiltonian"] = {"first": float(known[0]) if len(known) else None,
                             "last": float(known[-1]) if len(known) else None,
                             "max_rise": float(rises.max()) if len(rises) else 0.0,
                             "rising_ticks": int(np.sum(rises > 0))}
    report.update(message_stats(recording, len(traj.t) - 1, traj.q.shape[1]))
    report["undecodable"] = undecodable(recording)
    if plots is not None:
        from swarm.tools.figures import recording_figures
        report["figures"] = [str(p) for p in recording_figures(scenario, traj, closest, hamiltonian, plots)]
    return report


def run(args: argparse.Namespace) -> int:
    report = analyze(args.recording, Path(args.plots) if args.plots else None)
    if not report["complete"]:
        print(f"swarm analyze: {args.recording} has no footer (cut short?): recovered "
              f"{report['recovered']['messages']} messages; reading stopped at: {report['recovered']['stopped_by']}",
              file=sys.stderr)
    if "error" in report:
        print(f"swarm analyze: error: {report['error']}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(report))
        return 0
    for key, value in report["metrics"].items():
        print(f"{key:>22}: {value}")
    h = report["hamiltonian"]
    if h["first"] is not None:
        print(f"{'hamiltonian':>22}: {h['first']:.4g} -> {h['last']:.4g}, rose on {h['rising_ticks']} ticks")
    print(f"{'messages':>22}: {report['messages']} on {len(report['channels'])} channels")
    lat = report["sense_to_command_ms"]
    if lat:
        print(f"{'sense->command':>22}: p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms")
    missing = sum(len(v) for v in report["missing_ticks"].values())
    print(f"{'robots missing ticks':>22}: {missing}")
    bad = sum(sum(reasons.values()) for reasons in report["undecodable"].values())
    print(f"{'undecodable messages':>22}: {bad}")
    return 0
