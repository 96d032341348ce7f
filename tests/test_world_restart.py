"""Real processes: the world is SIGKILLed and restarted under running robots."""

import threading
import time

import numpy as np
import pytest
from conftest import ROOT
from processes import Started, free_port

from swarm.messages import Command, Event
from swarm.tools.run.children import wait_for_port
from swarm.transport import client_args, open_session

pytestmark = pytest.mark.integration
SCENARIO = str(ROOT / "tests" / "data" / "golden.toml")   # 4 robots


def test_robots_stop_when_the_world_dies_and_resume_when_it_is_back(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    connect = ["--connect", endpoint]
    with Started(tmp_path / "logs") as started:
        router = started.start("router", ["router", "--listen", endpoint])
        assert wait_for_port(port, 20.0)
        others = [started.start("leader", ["leader", SCENARIO, *connect])]
        others += [started.start(f"robot-{i}", ["robot", "--id", str(i), "--scenario", SCENARIO, *connect])
                   for i in range(4)]
        world_argv = ["world", SCENARIO, "--mode", "realtime", "--duration", "60", *connect]
        commands, lock = [], threading.Lock()
        with open_session(client_args(endpoint)) as session:
            def on(sample):
                with lock:
                    commands.append((time.monotonic(), Command.unpack(sample.payload.to_bytes())))
            session.declare_subscriber("swarm/robot/*/cmd", on)
            collisions: list[Event] = []
            session.declare_subscriber("swarm/world/events", lambda sample: collisions.extend(
                e for e in [Event.unpack(sample.payload.to_bytes())] if e.kind == "collision"))
            world = started.start("world", world_argv)

            def wait_until(predicate, timeout):
                deadline = time.monotonic() + timeout
                while time.monotonic() < deadline:
                    with lock:
                        if predicate(list(commands)):
                            return True
                    time.sleep(0.05)
                return False

            assert wait_until(lambda c: {m.robot for _, m in c if m.tick >= 20} == {0, 1, 2, 3}, 60)
            world.kill()
            world.wait()
            killed = time.monotonic()

            # every robot commands zero once it has heard no sense for 3 ticks: only its own watchdog
            # sends a command with no world to answer (how soon is the robot's unit test, not this one's)
            def stopped(c: list[tuple[float, Command]]) -> bool:
                return {m.robot for t, m in c if t > killed and not np.any(m.velocity)} == {0, 1, 2, 3}

            assert wait_until(stopped, 60)
            world = started.start("world", world_argv)
            restarted = time.monotonic()

            def resumed(c: list[tuple[float, Command]]) -> set[int]:
                return {m.robot for t, m in c if t > restarted and 0 < m.tick < 20 and np.any(m.velocity)}

            assert wait_until(lambda c: resumed(c) == {0, 1, 2, 3}, 60)
            assert all(proc.poll() is None for proc in [router, *others, world])
            assert collisions == []
