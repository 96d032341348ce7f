"""`swarm sim --record`: the in-process engine's run as the same MCAP channels a
recorded `swarm up` run has, so every recording tool works on both.

Stamps are simulated: the run starts at the wall clock of its start and
tick k is stamped k * dt later.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from swarm.keys import Keys
from swarm.messages import Command, Event, Leader, Sense, WorldState
from swarm.tools.record.mcap_file import RecordingWriter, metadata_for
from swarm.world.model import Snapshot, WorldModel
from swarm.world.outbound import sense_messages, state_message
from swarm.world.scenario import Scenario


class SimRecorder:
    def __init__(self, path: str, scenario: Scenario, prefix: str = "swarm") -> None:
        self.writer = RecordingWriter(path, metadata_for(scenario.text))
        self.keys = Keys(prefix)
        self.dt_ns = int(round(scenario.world.dt * 1e9))
        self.start_ns = time.time_ns()
        self.tick_ns = self.start_ns
        self.last_tick = 0
        self.n = scenario.robots.count
        self.model = scenario.robots.model

    def _put(self, key: str, message: Command | Event | Leader | Sense | WorldState) -> None:
        self.writer.add(key, message.pack(), message.stamp_ns, message.stamp_ns)

    def tick(self, k: int, world: WorldModel, q_gamma: np.ndarray, p_gamma: np.ndarray, snapshot: Snapshot,
             command: np.ndarray | None) -> None:
        stamp = self.start_ns + k * self.dt_ns
        self.tick_ns, self.last_tick = stamp, k
        if k == 0:
            self._put(self.keys.events, Event(kind="started", tick=0, detail={"mode": "sim"}, stamp_ns=stamp))
        self._put(self.keys.state, state_message(world, np.ones(self.n, bool), stamp_ns=stamp))
        leader = Leader(tick=k, time=world.time, q=q_gamma, p=p_gamma, stamp_ns=stamp)
        self._put(self.keys.leader, leader)
        for i, sense in enumerate(sense_messages(world, snapshot.detections, snapshot.ranges, stamp, leader)):
            self._put(self.keys.sense(i), sense)
        if command is not None:
            for i in range(self.n):
                # sense_stamp_ns = 0: a simulated run has no latency to report
                self._put(self.keys.cmd(i), Command(robot=i, tick=k, velocity=command[i], stamp_ns=stamp,
                                                    model=self.model))

    def finished(self, metrics: dict[str, Any]) -> None:
        self._put(self.keys.events, Event(kind="finished", tick=self.last_tick, detail={"metrics": metrics},
                                          stamp_ns=self.tick_ns))

    def close(self) -> None:
        self.writer.close()
