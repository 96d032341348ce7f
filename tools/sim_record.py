"""`swarm sim --record`: the in-process engine's run as the same MCAP channels a
recorded `swarm up` run has, so every recording tool works on both.

Stamps are simulated: the run starts at the wall clock of its start and
tick k is stamped k * dt later.
"""

from __future__ import annotations

import time

import numpy as np

from swarm.messages import Command, Event, Leader, Scan, Sense, WorldState
from swarm.transport import Keys
from tools.recording import RecordingWriter, metadata_for
from world.model import WorldModel
from world.scenario import Scenario


class SimRecorder:
    def __init__(self, path: str, scenario: Scenario, prefix: str = "swarm") -> None:
        self.writer = RecordingWriter(path, metadata_for(scenario.text))
        self.keys = Keys(prefix)
        self.dt_ns = int(round(scenario.world.dt * 1e9))
        self.start_ns = time.time_ns()
        self.tick_ns = self.start_ns
        self.last_tick = 0
        self.n = scenario.robots.count

    def _put(self, key: str, message) -> None:
        self.writer.add(key, message.pack(), message.stamp_ns, message.stamp_ns)

    def tick(self, k: int, world: WorldModel, q_gamma, p_gamma, det, p_next, ranges=None) -> None:
        stamp = self.start_ns + k * self.dt_ns
        self.tick_ns, self.last_tick = stamp, k
        if k == 0:
            self._put(self.keys.events, Event(kind="started", tick=0, detail={"mode": "sim"}, stamp_ns=stamp))
        tracked = world.metrics.min_distance
        self._put(self.keys.state, WorldState(tick=k, time=world.time, q=world.q, p=world.p,
                                              alive=np.ones(self.n, np.uint8),
                                              min_distance=tracked if np.isfinite(tracked) else -1.0,
                                              stamp_ns=stamp))
        self._put(self.keys.leader, Leader(tick=k, time=world.time, q=q_gamma, p=p_gamma, stamp_ns=stamp))
        pose = np.zeros(3)
        scanner = world.scenario.sensing.scanner
        for i in range(self.n):
            pose[:2] = world.q[i]
            if ranges is None:
                points, scan = det.points[det.of(i)], None
            else:
                pose[2] = world.headings[i]
                points = np.zeros((0, 2))
                scan = Scan(scanner.start, scanner.increment, scanner.range_min, scanner.range_max, ranges[i])
            self._put(self.keys.sense(i), Sense(robot=i, tick=k, time=world.time, dt=world.dt, pose=pose.copy(),
                                                velocity=world.p[i], points=points, stamp_ns=stamp, scan=scan))
        if p_next is not None:
            for i in range(self.n):
                # sense_stamp_ns = 0: a simulated run has no latency to report
                self._put(self.keys.cmd(i), Command(robot=i, tick=k, velocity=p_next[i], stamp_ns=stamp))

    def finished(self, metrics: dict) -> None:
        self._put(self.keys.events, Event(kind="finished", tick=self.last_tick, detail={"metrics": metrics},
                                          stamp_ns=self.tick_ns))

    def close(self) -> None:
        self.writer.close()
