"""Hostile peers on a real run: absurd values, a huge payload, a flood and forged ticks
change nothing lasting (real processes, real zenoh on loopback)."""

import json
import os
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh
from processes import KEYS, Watch, alive, observer, session_as, swarm_up

from swarm.messages import Command, Leader, Sense
from swarm.transport import RATE_FACTOR

pytestmark = pytest.mark.integration
FLOOD_S = 10.0


def _finished(up, pids: dict, metrics: Path) -> dict:
    """After the attacks: nobody died, and the open-ended run, ended by SIGTERM, finishes with
    exit 0; its metrics and runtime."""
    assert all(alive(pid) for pid in pids.values()), "a process died"
    os.kill(up.proc.pid, signal.SIGTERM)
    code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    return json.loads(metrics.read_text())


def test_robot_2s_own_credentials_cannot_crash_stall_or_speed_up_the_swarm(tmp_path):
    """--secure: with robot 2's own credentials, a 1e200 command, a 16 MB map and a
    10 s flood at the highest rate a BLOCK publisher reaches, in one run."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--secure", "--mode", "realtime", "--duration", "inf",
                  "--metrics", str(metrics)) as up:
        pids = up.pids()
        keys = up.logs / "keys"
        with session_as(keys / "hosts/observer/zenoh.json5") as watcher, \
                session_as(keys / "hosts/robot-2/zenoh.json5") as attacker:
            states = Watch(watcher)
            states.until_tick(20)
            cmd2 = attacker.declare_publisher(KEYS.cmd(2), congestion_control=zenoh.CongestionControl.BLOCK)
            # 1e200 m/s for 5 ticks, while robot 2 itself is paused (its own command would come first)
            os.kill(pids["robot-2"], signal.SIGSTOP)
            try:
                for _ in range(5):
                    tick = states.tick
                    cmd2.put(Command(robot=2, tick=tick, velocity=np.array([1e200, 0.0])).pack())
                    while states.tick == tick:
                        time.sleep(0.005)
            finally:
                os.kill(pids["robot-2"], signal.SIGCONT)
            cmd2.put(msgpack.packb({"v": 1, "type": "cmd", "junk": b"x" * 16_000_000}))
            flood = Command(robot=2, tick=0, velocity=np.zeros(2)).pack()
            flood_start, sent = time.monotonic(), 0
            while time.monotonic() - flood_start < FLOOD_S:
                cmd2.put(flood)
                sent += 1
            flood_end = time.monotonic()
            time.sleep(0.5)
            report = _finished(up, pids, metrics)
            rows, late = list(states.rows), list(states.late)
    runtime, result = report["runtime"], report["metrics"]
    assert result["collisions"] == 0
    assert max(speed for _, _, speed in rows) <= 1.0 + 1e-9, "a robot moved faster than max_speed"
    assert runtime["clamped"]["speed"] >= 1 and runtime["drops"].get("too large") == 1, runtime
    # a flood: ten times the router's budget for robot 2's key at the least, however slowly this machine
    # published it; the router dropped it, so it never reached the world's decoder
    budget = RATE_FACTOR / 0.1 * (flood_end - flood_start)      # faults.toml: dt = 0.1 s
    assert sent >= 10 * budget and runtime["drops"].get("over budget", 0) < 0.01 * sent, (sent, runtime["drops"])
    # the swarm was not stalled: the world went on ticking and the others' commands went on arriving.
    # Both margins follow this run's own tick period before the flood, not a nominal 10 Hz; how
    # many commands a flood makes late is `swarm bench flood`'s number, not this test's
    before = states.seconds_per_tick(end=flood_start)
    window = [i for i, (t, _, _) in enumerate(rows) if flood_start <= t <= flood_end]
    assert len(window) >= 0.5 * (flood_end - flood_start) / before, (len(window), before)
    others = np.arange(len(late[0])) != 2
    late_each = (late[window[-1]].astype(np.int64) - late[window[0]])[others]
    late_during = int(late_each.sum())
    ticks_during = rows[window[-1]][1] - rows[window[0]][1]
    # every other robot still had commands on time during the flood: a stalled world or a flooded
    # decoder makes them all late. Not a fraction: at load 64 on 2 cores (the flood loop itself takes
    # one) 84% were late, a number of the machine, not of the swarm
    assert (late_each < ticks_during).all(), (late_each.tolist(), ticks_during)
    print(f"flood: {sent} messages in {flood_end - flood_start:.1f} s; world drops {runtime['drops']}; "
          f"states during it {len(window)} ({before:.3f} s a tick before it); "
          f"others late during it {late_during} of {ticks_during * others.sum()}")


def test_a_1e308_leader_and_a_forged_tick_change_nothing_lasting(tmp_path):
    """Unsecured, anyone may put anything: a leader of 1e308 and a sense for robot 3 with
    tick 2^63; the world drops the leader, so no robot gets it relayed, and robot 3 goes on
    commanding the world's ticks after the forged sense."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--open", "--mode", "realtime", "--duration", "inf",
                  "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            states = Watch(session, commands_of=(3,))
            states.until_tick(20)
            session.put(KEYS.leader, Leader(tick=states.tick, time=0.0, q=np.full(2, 1e308),
                                            p=np.full(2, 1e308)).pack())
            forged_at, forged_tick = time.monotonic(), states.tick
            session.put(KEYS.sense(3), Sense(robot=3, tick=2**63, time=0.0, dt=0.1, pose=np.zeros(3),
                                             velocity=np.zeros(2), points=np.zeros((0, 2))).pack())
            states.until_tick(forged_tick + 40)   # 4 s of the run after the forgeries
            report = _finished(up, pids, metrics)
            commands_3, rows = list(states.commands[3]), list(states.rows)
    assert report["metrics"]["collisions"] == 0
    assert report["runtime"]["drops"].get("out of bounds") == 1, report["runtime"]["drops"]
    assert max(speed for _, _, speed in rows) <= 1.0 + 1e-9
    # a forged tick would have made robot 3 ignore every later sense as stale: it answers most of them
    after = {tick for t, tick in commands_3 if t > forged_at and tick > forged_tick}
    ran = max(tick for _, tick, _ in rows) - forged_tick
    assert len(after) >= 0.5 * ran, f"robot 3 commanded {len(after)} of the {ran} ticks after the forgery"
    robot3 = json.loads(up.log("robot-3").strip().splitlines()[-1])["drops"]
    # the world dropped the leader (above); a robot reads γ only as the world relays it
    assert robot3 == {"tick jump": 1}, robot3
