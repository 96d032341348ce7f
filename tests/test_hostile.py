"""Hostile peers on a real run: absurd values, a huge payload, a flood and forged ticks
change nothing lasting (real processes, real zenoh on loopback)."""

import json
import os
import signal
import time

import msgpack
import numpy as np
import pytest
import zenoh

from processes import alive, observer, swarm_up
from swarm.keys import Keys
from swarm.messages import Command, Leader, Sense, WorldState
from swarm.transport import Drops, decoding_callback

pytestmark = pytest.mark.integration
KEYS = Keys()


class States:
    """Every world state's arrival time, tick and fastest robot."""

    def __init__(self, session):
        self.rows: list[tuple[float, int, float]] = []
        self.late: list[np.ndarray] = []
        self.commands_3: list[int] = []
        drops = Drops("test")
        session.declare_subscriber(KEYS.state, decoding_callback(WorldState, drops, self._state))
        session.declare_subscriber(KEYS.cmd(3), decoding_callback(Command, drops, self._cmd))

    def _state(self, state, _key):
        self.rows.append((time.monotonic(), state.tick, float(np.hypot(*state.p.T).max())))
        self.late.append(state.late.copy())

    def _cmd(self, command, _key):
        self.commands_3.append(command.tick)

    @property
    def tick(self) -> int:
        return self.rows[-1][1] if self.rows else -1


def test_absurd_values_a_huge_payload_a_flood_and_forged_ticks_change_nothing_lasting(tmp_path):
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--mode", "realtime", "--duration", "25", "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            states = States(session)
            deadline = time.monotonic() + 60
            while states.tick < 20:
                assert time.monotonic() < deadline, "the run never started"
                time.sleep(0.05)
            cmd2 = session.declare_publisher(KEYS.cmd(2), congestion_control=zenoh.CongestionControl.BLOCK)
            # robot 2's key: a well-formed command of 1e200 m/s for the current tick, for 5
            # ticks, while robot 2 itself is paused (its own command would come first and win)
            os.kill(pids["robot-2"], signal.SIGSTOP)
            try:
                for _ in range(5):
                    tick = states.tick
                    cmd2.put(Command(robot=2, tick=tick, velocity=np.array([1e200, 0.0])).pack())
                    while states.tick == tick:
                        time.sleep(0.005)
            finally:
                os.kill(pids["robot-2"], signal.SIGCONT)
            # a 16 MB msgpack map on the same key
            cmd2.put(msgpack.packb({"v": 1, "type": "cmd", "junk": b"x" * 16_000_000}))
            # a leader of 1e308 (finite, so no decoder refuses it)
            session.put(KEYS.leader, Leader(tick=states.tick, time=0.0, q=np.full(2, 1e308),
                                            p=np.full(2, 1e308)).pack())
            # a forged sense of robot 3 from the far future
            forged_at = time.monotonic()
            session.put(KEYS.sense(3), Sense(robot=3, tick=2**63, time=0.0, dt=0.1, pose=np.zeros(3),
                                             velocity=np.zeros(2), points=np.zeros((0, 2))).pack())
            # then a flood of copies of a command on robot 2's key for 3 s
            flood = Command(robot=2, tick=0, velocity=np.zeros(2)).pack()
            flood_start, sent = time.monotonic(), 0
            while time.monotonic() - flood_start < 3.0:
                cmd2.put(flood)
                sent += 1
            flood_end = time.monotonic()
            time.sleep(1.0)
            assert all(alive(pid) for pid in pids.values()), "a process died"
            code, _, stderr = up.wait(timeout=120)
            assert code == 0, stderr
            rows, commands_3, late = list(states.rows), list(states.commands_3), list(states.late)
    report = json.loads(metrics.read_text())
    runtime, result = report["runtime"], report["metrics"]
    assert result["collisions"] == 0
    assert max(speed for _, _, speed in rows) <= 1.0 + 1e-9, "a robot moved faster than max_speed"
    drops = runtime["drops"]
    assert drops.get("out of bounds", 0) >= 1 and drops.get("too large", 0) == 1, drops
    assert runtime["clamped"]["speed"] >= 1
    # the flood never reached the world's decoder: the router lets through 40 puts/s per key
    assert sent > 10_000 and drops.get("over budget", 0) + runtime["stale_commands"] < 0.01 * sent, (sent, drops)
    # the world kept ticking through the flood (at 10 Hz, 30 states in 3 s), and the others kept up
    window = [i for i, (t, _, _) in enumerate(rows) if flood_start <= t <= flood_end]
    assert len(window) >= 0.9 * 10 * (flood_end - flood_start), len(window)
    others = np.arange(len(late[0])) != 2
    late_during = int((late[window[-1]].astype(np.int64) - late[window[0]])[others].sum())
    ticks_during = rows[window[-1]][1] - rows[window[0]][1]
    assert late_during <= 0.05 * ticks_during * others.sum(), (late_during, ticks_during)
    # robot 3 refused the forged tick and went on commanding within a second
    assert any(tick > 0 for tick in commands_3)
    robot3 = json.loads(up.log("robot-3").strip().splitlines()[-1])["drops"]
    assert robot3.get("tick jump") == 1, robot3
    print(f"flood: {sent} messages in {flood_end - flood_start:.1f} s; world drops {drops}; "
          f"states during the flood: {len(window)}; others late during it: {late_during} of "
          f"{ticks_during * others.sum()}")
