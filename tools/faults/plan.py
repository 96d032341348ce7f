"""Fault plans for `swarm faults`: what goes wrong, to whom, and when.

A plan is a TOML file; times are seconds after the world's first tick::

    tolerance = 0.04        # m/s: velocity consensus = every robot within this of the mean
    hold = 1.0              # s the consensus must hold to count as recovered

    [[fault]]
    kind = "partition"      # the robot's link is cut (a pulled cable)
    target = "robot-3"
    at = 15.0
    duration = 5.0

    [[fault]]
    kind = "degrade"        # frames lost and delayed on the robot's link
    target = "robot-5"
    at = 30.0
    duration = 10.0
    loss = 0.2
    delay_ms = 100
    jitter_ms = 20

    [[fault]]
    kind = "kill"           # SIGKILL; restarted after restart_after s if given
    target = "router"       # robot-i, leader, world, router, recorder
    at = 50.0
    restart_after = 1.0

    [[fault]]
    kind = "pause"          # SIGSTOP, then SIGCONT after duration
    target = "robot-2"
    at = 60.0
    duration = 2.0

Faults may not overlap: each one's effects are measured from its start to
the next one's start (or the end of the run).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from swarm.config import PLANS, ConfigError, Table, read_source

KINDS = ("partition", "degrade", "kill", "pause")
LINK_KINDS = ("partition", "degrade")
PROCESSES = ("leader", "world", "router", "recorder")
# A link delay longer than this (ms) is no longer a degraded link but a partition,
# which has its own fault kind; 1e300 overflowed the proxy's timers.
MAX_DELAY_MS = 60_000.0
# ASCII digits: \d also matches "٣", which int() reads but no robot id is spelt with.
_ROBOT = re.compile(r"robot-([0-9]{1,6})$")


@dataclass(frozen=True)
class Fault:
    kind: str
    target: str
    at: float
    duration: float = 0.0               # partition, degrade, pause
    restart_after: float | None = None  # kill
    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    @property
    def robot(self) -> int | None:
        match = _ROBOT.match(self.target)
        return int(match.group(1)) if match else None

    @property
    def link_robot(self) -> int:
        """The robot whose link a partition or degrade fault is on (_fault refuses any other target)."""
        robot = self.robot
        if robot is None:
            raise ValueError(f"a {self.kind} fault on {self.target!r} is not on a robot's link")
        return robot

    @property
    def end(self) -> float:
        """When the fault is over: the link or process is back (a kill without restart: at once)."""
        if self.kind == "kill":
            return self.at + (self.restart_after or 0.0)
        return self.at + self.duration

    def describe(self) -> str:
        if self.kind == "degrade":
            what = f"{self.loss:.0%} loss, {self.delay_s * 1e3:.0f}±{self.jitter_s * 1e3:.0f} ms"
            return f"degrade {self.target} ({what}, {self.duration:g} s)"
        if self.kind == "kill":
            again = f", restart after {self.restart_after:g} s" if self.restart_after is not None else ""
            return f"SIGKILL {self.target}{again}"
        if self.kind == "pause":
            return f"SIGSTOP {self.target} for {self.duration:g} s"
        return f"partition {self.target} for {self.duration:g} s"


@dataclass(frozen=True)
class FaultPlan:
    faults: tuple[Fault, ...]
    tolerance: float = 0.04
    hold: float = 1.0
    path: str = "<plan>"

    def validate_for(self, robots: int, duration: float, recording: bool) -> None:
        """Errors a plan has only against a given run."""
        for i, f in enumerate(self.faults):
            where = f"{self.path}: fault[{i}]"
            if f.robot is not None and f.robot >= robots:
                raise ConfigError(f"{where}.target: {f.target!r}, but the scenario has {robots} robots")
            if f.target == "recorder" and not recording:
                raise ConfigError(f"{where}.target: 'recorder' needs --record")
            if f.end >= duration:
                raise ConfigError(f"{where}: ends at {f.end:g} s, after the run ({duration:g} s)")


def load_plan(spec: str | Path) -> FaultPlan:
    """A plan file, or a built-in plan by name (scenarios/plans/)."""
    source = read_source(spec, PLANS, "fault plan")
    path = source.name
    top = Table(source.data, "", path)
    tolerance = top.get("tolerance", float, 0.04, positive=True)
    hold = top.get("hold", float, 1.0, minimum=0.0)
    entries = top.get("fault", list)
    top.done()
    faults = tuple(_fault(Table(entry, f"fault[{i}]", path)) for i, entry in enumerate(entries))
    if not faults:
        raise ConfigError(f"{path}: fault: the plan has no faults")
    for i, (a, b) in enumerate(zip(faults, faults[1:], strict=False), start=1):
        if b.at < a.end:
            raise ConfigError(f"{path}: fault[{i}].at: {b.at:g} s is before the previous fault ends "
                              f"({a.end:g} s); faults may not overlap")
    return FaultPlan(faults, tolerance, hold, path)


def _fault(t: Table) -> Fault:
    kind = t.get("kind", str, choices=KINDS)
    target = t.get("target", str)
    if not (_ROBOT.match(target) or target in PROCESSES):
        raise t.error("target", f"expected robot-<i> or one of {', '.join(PROCESSES)}; got {target!r}")
    if kind in LINK_KINDS and not _ROBOT.match(target):
        raise t.error("target", f"a {kind} fault is on a robot's link; got {target!r}")
    at = t.get("at", float, minimum=0.0)
    duration, restart, loss, delay, jitter = 0.0, None, 0.0, 0.0, 0.0
    if kind == "kill":
        restart = t.get("restart_after", float, None, minimum=0.0)
        if restart is None and target in ("world", "router"):
            raise t.error("restart_after", f"a run cannot go on without the {target}; give restart_after")
    else:
        duration = t.get("duration", float, positive=True)
    if kind == "degrade":
        loss = t.get("loss", float, 0.0, minimum=0.0)
        if loss > 1.0:
            raise t.error("loss", f"must be at most 1, got {loss!r}")
        delay = t.get("delay_ms", float, 0.0, minimum=0.0, maximum=MAX_DELAY_MS) / 1e3
        jitter = t.get("jitter_ms", float, 0.0, minimum=0.0, maximum=MAX_DELAY_MS) / 1e3
        if jitter > delay:
            raise t.error("jitter_ms", "must not exceed delay_ms")
    t.done()
    return Fault(kind, target, at, duration, restart, loss, delay, jitter)
