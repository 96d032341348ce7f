"""`swarm analyze FILE.mcap ... [--json] [--plots DIR]`: what a recording says.

The metrics object (docs/contract.md) is recomputed from the recorded
world states with the scenario kept in the file's metadata, by the same
code the world uses, so a recorded lockstep run gives exactly the metrics
`swarm up --json` printed. Also: the Hamiltonian over time, message counts
per channel, gaps (ticks a robot's sense or command is missing), the
sense-to-command latency, and how much of a damaged file was recovered.
Several files (one per run): each one's summary, then a table of their metrics.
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
from swarm.drive import Drive, make_drive
from swarm.keys import message_type
from swarm.messages import MESSAGES, BadMessage, Command, Leader, Sense, WorldState
from swarm.tools.record.mcap_file import RecordedMessage, Recording, read_header, stream_messages
from swarm.world.engine import hamiltonian_of
from swarm.world.model import WorldModel
from swarm.world.scenario import Scenario, scenario_from_text

# A scenario in a file's metadata longer than this is not one (a built-in one is 1.3 KiB;
# the world announces at most swarm/messages.py MAX_SCENARIO_BYTES, `--scenario` may give more).
MAX_RECORDED_SCENARIO_CHARS = 1 << 20


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", metavar="FILE.mcap",
                        help="one or more recordings; with several, a summary of each and a table of their metrics")
    parser.add_argument("--json", action="store_true",
                        help="print the analysis as one JSON object (several files: one per line)")
    parser.add_argument("--plots", metavar="DIR",
                        help="write Fig. 4, 5, 6 and 10 style PNGs here (several files: in DIR/FILE-STEM/)")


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


# Bounds on what one analysis keeps (a file from outside may hold any number of
# messages): at most MAX_ROBOT_TICKS robot-ticks of states (64 MB of q and p,
# 200 robots for 10 000 ticks), and the first MAX_LATENCIES latency samples.
MAX_ROBOT_TICKS = 1 << 21
MAX_LATENCIES = 1 << 20


class Collected:
    """What one streaming pass over a recording keeps, bounded whatever the file
    holds: per-tick rows of the states and leaders (indexed by tick, up to
    MAX_ROBOT_TICKS / N ticks), which robot-ticks a sense and a command were seen
    for, per-channel counts and gaps, and what was undecodable or out of bounds."""

    def __init__(self, robots: int, path: str | Path, drive: Drive) -> None:
        self.path, self.robots, self.drive = path, robots, drive
        self.span = max(1, MAX_ROBOT_TICKS // max(robots, 1))
        # np.zeros maps pages lazily: only the ticks a file holds cost memory
        self.q = np.zeros((self.span, robots, 2))
        self.p = np.zeros((self.span, robots, 2))
        self.time = np.zeros(self.span)
        self.have = np.zeros(self.span, dtype=bool)
        self.stamp = np.zeros(self.span, dtype=np.int64)   # log time of each tick's first state
        self.alive = np.ones((self.span, robots), dtype=np.uint8)
        self.q_gamma = np.full((self.span, 2), np.nan)
        self.p_gamma = np.full((self.span, 2), np.nan)
        self.seen = {"sense": np.zeros((robots, self.span), dtype=bool),
                     "cmd": np.zeros((robots, self.span), dtype=bool)}
        # robot-ticks clipped per tick, by the names of the drive's own limits
        self.clipped = {name: np.zeros(self.span, dtype=np.int64) for name in drive.saturation}
        self.state_robots: tuple[int, int] | None = None   # (robots, tick) of the first state
        self.extra_robots = 0
        self.channels: Counter = Counter()
        self.last_log: dict[str, int] = {}
        self.max_gap: dict[str, int] = {}
        self.latency: list[float] = []
        self.bad: dict[str, Counter] = defaultdict(Counter)
        self.beyond: Counter = Counter()

    def add(self, m: RecordedMessage) -> None:
        self.channels[m.topic] += 1
        last = self.last_log.get(m.topic)
        if last is not None:
            self.max_gap[m.topic] = max(self.max_gap.get(m.topic, 0), abs(m.log_time - last))
        self.last_log[m.topic] = m.log_time
        kind = message_type(m.topic)
        if kind is None:
            return
        try:
            message = MESSAGES[kind].unpack(m.data)
        except BadMessage as e:
            self.bad[kind][e.reason] += 1
            return
        # MESSAGES[kind] unpacks to that kind's class: the isinstance checks pick the branch kind would
        if isinstance(message, WorldState):
            self._state(message, m.log_time)
        elif isinstance(message, Leader):
            if 0 <= message.tick < self.span:
                self.q_gamma[message.tick], self.p_gamma[message.tick] = message.q, message.p
        elif isinstance(message, Sense | Command) and kind in self.seen:
            self._robot_tick(kind, message)

    def _state(self, state: WorldState, log_time: int) -> None:
        n = len(state.q)
        if self.state_robots is None:
            self.state_robots = (n, state.tick)
            if n == 0:
                raise ConfigError(f"{self.path}: the recorded world state of tick {state.tick} has no robots")
            if n < self.robots:
                raise ConfigError(f"{self.path}: the recorded states have {n} robots, fewer than the "
                                  f"scenario's {self.robots}")
            self.extra_robots = n - self.robots
        elif n != self.state_robots[0]:
            raise ConfigError(f"{self.path}: the robot count changes between ticks ({self.state_robots[0]} at "
                              f"tick {self.state_robots[1]}, {n} at tick {state.tick})")
        if not 0 <= state.tick < self.span:
            self.beyond["state"] += 1
            return
        k, n = state.tick, self.robots
        self.q[k], self.p[k], self.time[k] = state.q[:n], state.p[:n], state.time
        self.alive[k] = state.alive[:n]
        if not self.have[k]:
            self.stamp[k] = log_time
        self.have[k] = True

    def _robot_tick(self, kind: str, message: Sense | Command) -> None:
        if not (0 <= message.robot < self.robots and 0 <= message.tick < self.span):
            self.beyond[kind] += 1
            return
        first = not self.seen[kind][message.robot, message.tick]
        self.seen[kind][message.robot, message.tick] = True
        if not isinstance(message, Command):  # kind "cmd"
            return
        if first and self.clipped:
            for name, hits in self.drive.clipped(message.velocity.reshape(1, 2)).items():
                self.clipped[name][message.tick] += hits
        if message.sense_stamp_ns and len(self.latency) < MAX_LATENCIES:
            self.latency.append((message.stamp_ns - message.sense_stamp_ns) / 1e6)

    def trajectory(self) -> Trajectory:
        ticks = np.nonzero(self.have)[0]
        return Trajectory(tick=ticks.astype(np.int64), t=self.time[ticks], q=self.q[ticks], p=self.p[ticks],
                          q_gamma=self.q_gamma[ticks], p_gamma=self.p_gamma[ticks])

    def saturation(self, ticks: int) -> dict[str, int]:
        """Robot-ticks whose command the drive's own limits clipped (a unicycle's wheel limits):
        the first recorded command of each robot for each tick that moved robots (0 … ticks - 1)."""
        return {name: int(hits[:ticks].sum()) for name, hits in self.clipped.items()}

    def undecodable(self) -> dict[str, dict[str, int]]:
        """Recorded messages that a receiver would drop, by type and reason (the
        recorder keeps what was on the wire, garbage included)."""
        return {kind: dict(reasons) for kind, reasons in sorted(self.bad.items())}

    def message_stats(self, ticks: int) -> dict:
        # Every state gets a sense message; the commands that move robots are
        # those of ticks 0 … T-1 (an answer to the last sense is never applied).
        expected = {"sense": ticks + 1, "cmd": ticks}
        missing = {}
        for kind, seen in self.seen.items():
            lacking = expected[kind] - seen[:, :expected[kind]].sum(axis=1)
            missing[kind] = {str(r): int(lacking[r]) for r in range(self.robots) if lacking[r]}
        lat = np.array(self.latency)
        return {"channels": dict(sorted(self.channels.items())), "missing_ticks": missing,
                "max_gap_ms": {k: self.max_gap.get(k, 0) / 1e6 for k in sorted(self.channels)},
                "sense_to_command_ms": ({"p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                                         "count": len(lat)} if len(lat) else {})}


def collect(path: str | Path) -> tuple[Recording, Scenario, Collected]:
    """Two streaming passes: the file's header (metadata: the scenario), then its messages."""
    header = read_header(path)
    scenario = recorded_scenario(header, path)
    robots = scenario.robots
    collected = Collected(robots.count, path, make_drive(robots.model, robots.offset, robots.v_max, robots.omega_max))
    recording = Recording()
    for m in stream_messages(path, recording):
        collected.add(m)
    recording.metadata = header.metadata
    return recording, scenario, collected


def trajectory(path: str | Path) -> Trajectory:
    """The recorded truth of a file (streamed, bounded: see Collected)."""
    return collect(path)[2].trajectory()


def replay_metrics(scenario: Scenario, traj: Trajectory,
                   collected: Collected | None = None) -> tuple[dict, np.ndarray, np.ndarray]:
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
    if world.drive.saturation and collected is not None:
        world.saturated = collected.saturation(int(traj.tick[-1]))
    world.q, world.p = traj.q[last], traj.p[last]
    metrics = world.summary(traj.q_gamma[last], traj.p_gamma[last])
    # the run's length is its last tick, not how many states were recorded (a gap is not a shorter run)
    metrics["ticks"] = int(traj.tick[-1])
    return metrics, hamiltonian, closest


def recorded_scenario(recording: Recording, path: str | Path) -> Scenario:
    """The scenario that ran, as the recording's metadata keeps it."""
    text = recording.metadata.get("swarm", {}).get("scenario", "")
    if not text:
        raise ConfigError(f"{path}: the recording has no scenario in its swarm metadata (no world announced "
                          "one while it recorded: give `swarm record --scenario`)")
    if len(text) > MAX_RECORDED_SCENARIO_CHARS:
        raise ConfigError(f"{path}: the scenario in its swarm metadata is {len(text)} characters, more than a "
                          f"scenario file has (at most {MAX_RECORDED_SCENARIO_CHARS})")
    return scenario_from_text(text, f"{path}#metadata")


def analyze(path: str | Path, plots: Path | None = None) -> dict:
    recording, scenario, collected = collect(path)
    report: dict = {"file": str(path), "complete": recording.complete, "messages": recording.count}
    if not recording.complete:
        report["recovered"] = {"messages": recording.count, "stopped_by": recording.error or "end of file"}
    if recording.skipped:
        report["skipped"] = dict(recording.skipped)
    if collected.extra_robots:
        report["extra_robots"] = collected.extra_robots
    if collected.beyond:
        report["beyond_bounds"] = dict(collected.beyond)
    traj = collected.trajectory()
    if len(traj.t) == 0:
        report["error"] = "no world state was recorded"
        return report
    metrics, hamiltonian, closest = replay_metrics(scenario, traj, collected)
    report["metrics"] = metrics
    known = hamiltonian[np.isfinite(hamiltonian)]  # H needs gamma: ticks without a leader have none
    rises = np.diff(hamiltonian)
    rises = rises[np.isfinite(rises)]
    report["hamiltonian"] = {"first": float(known[0]) if len(known) else None,
                             "last": float(known[-1]) if len(known) else None,
                             "max_rise": float(rises.max()) if len(rises) else 0.0,
                             "rising_ticks": int(np.sum(rises > 0))}
    report["states_missing"] = int(traj.tick[-1]) + 1 - len(traj.t)
    report.update(collected.message_stats(int(traj.tick[-1])))
    report["undecodable"] = collected.undecodable()
    if plots is not None:
        from swarm.tools.figures import recording_figures
        report["figures"] = [str(p) for p in recording_figures(scenario, traj, closest, hamiltonian, plots)]
    return report


# Recordings one `swarm analyze` takes: a shell glob of a deployment's runs, not a disk's worth.
MAX_FILES = 10_000
# A reason in the combined table is clipped here: a file's error quotes its path and what it read.
MAX_REASON_CHARS = 400


def run(args: argparse.Namespace) -> int:
    files = args.recordings
    if len(files) > MAX_FILES:
        raise ConfigError(f"{len(files)} recordings: at most {MAX_FILES} at once")
    if len(files) == 1:
        return summary(files[0], Path(args.plots) if args.plots else None, args.json)
    stems = [Path(f).stem for f in files]
    rows: list[tuple[str, dict | str]] = []
    for i, path in enumerate(files):
        # two files of one name (run-1/r.mcap, run-2/r.mcap) get their figures apart
        stem = stems[i] if stems.count(stems[i]) == 1 else f"{i}-{stems[i]}"
        rows.append((path, _one_of_several(path, Path(args.plots) / stem if args.plots else None, args.json)))
    failed = [path for path, metrics in rows if isinstance(metrics, str)]
    if not args.json:
        print(combined_table(rows))
    if failed:   # one line for all of them: each one's reason is in its row
        print(f"swarm analyze: error: {len(failed)} of {len(files)} recordings have no metrics "
              f"({'the table says why' if not args.json else 'their JSON lines say why'})", file=sys.stderr)
        return 1
    return 0


def _one_of_several(path: str, plots: Path | None, as_json: bool) -> dict | str:
    """One file's summary on stdout; its metrics, or why it has none (the others are still analysed)."""
    try:
        report = analyze(path, plots)
    except BrokenPipeError:
        raise
    except (ConfigError, OSError) as e:
        report = {"file": path, "error": f"{e.strerror or e}" if isinstance(e, OSError) else str(e)}
    if "error" in report or not report.get("metrics"):
        reason = " ".join(str(report.get("error", "no metrics")).split())
        print(json.dumps({"file": path, "error": reason}) if as_json else f"== {path}: {reason}")
        return f"error: {reason}"[:MAX_REASON_CHARS]
    if not as_json:
        cut = "" if report["complete"] else f" (no footer: recovered {report['recovered']['messages']} messages)"
        print(f"== {path}{cut}")
    _say(path, report, as_json, warn=False)
    return report["metrics"]


def combined_table(rows: list[tuple[str, dict | str]]) -> str:
    """One line per file: its metrics, or why it has none."""
    names = next((list(r) for _, r in rows if isinstance(r, dict)), [])
    cells = [(path, [_cell(metrics.get(n, "")) for n in names] if isinstance(metrics, dict) else [metrics])
             for path, metrics in rows]
    widths = [max([len(n)] + [len(c[i]) for _, c in cells if len(c) > i]) for i, n in enumerate(names)]
    width = max(len(p) for p, _ in rows)
    lines = [f"{'file':<{width}}  " + "  ".join(f"{n:>{w}}" for n, w in zip(names, widths, strict=True))]
    for path, row in cells:
        lines.append(f"{path:<{width}}  " + "  ".join(f"{c:>{w}}" for c, w in zip(row, widths, strict=False)))
    return "\n".join(lines)


def _cell(value: object) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def summary(path: str, plots: Path | None, as_json: bool) -> int:
    report = analyze(path, plots)
    return _say(path, report, as_json)


def _say(path: str, report: dict, as_json: bool, warn: bool = True) -> int:
    """Print one file's report; warn: its warnings on stderr (one of several: in its summary)."""
    if not report["complete"] and warn:
        print(f"swarm analyze: {path} has no footer (cut short?): recovered "
              f"{report['recovered']['messages']} messages; reading stopped at: {report['recovered']['stopped_by']}",
              file=sys.stderr)
    if "extra_robots" in report and warn:
        print(f"swarm analyze: warning: the recorded states have {report['extra_robots']} more robots than the "
              "scenario; the extra ones are left out", file=sys.stderr)
    if "error" in report:
        print(f"swarm analyze: error: {path}: {report['error']}", file=sys.stderr)
        return 1
    if as_json:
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
