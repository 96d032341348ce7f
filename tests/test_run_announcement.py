"""The run's self-description without processes: the robot-side digest, the
wall-clock leader's tick numbering, the light robot install."""

import subprocess
import sys
import tomllib
from typing import Any

import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.config import robot_digest
from swarm.leader import FOLLOW_SLACK, WallTicks
from swarm.messages import BadMessage, Run

FAULTS = tomllib.loads((ROOT / "scenarios" / "faults.toml").read_text())


def _shuffled(data: dict, order: list[int]) -> dict:
    """The same tables with keys in another order (tables and their keys)."""
    def reorder(d):
        keys = list(d)
        keys = [keys[i % len(keys)] for i in order if keys] + keys
        seen = dict.fromkeys(keys)
        return {k: reorder(d[k]) if isinstance(d[k], dict) else d[k] for k in seen}
    return reorder(data)


@given(st.lists(st.integers(0, 50), max_size=12))
def test_the_digest_does_not_depend_on_order(order):
    assert robot_digest(_shuffled(FAULTS, order)) == robot_digest(FAULTS)


def test_the_digest_covers_what_robots_do_and_not_where_they_start():
    base = robot_digest(FAULTS)

    def changed(table, key, value):
        data = {k: dict(v) if isinstance(v, dict) else v for k, v in FAULTS.items()}
        data.setdefault(table, {})[key] = value
        return robot_digest(data)

    assert changed("controller", "c1_gamma", 0.3) != base
    assert changed("robots", "model", "unicycle") != base
    assert changed("robots", "max_speed", 1.0) != base
    assert changed("sensing", "cluster_threshold", 0.1) != base
    assert changed("world", "bounds", [[-10.0, -10.0], [10.0, 10.0]]) != base
    assert changed("escape", "gain", 1.0) != base             # a robot-side table the world does not know
    assert changed("controller", "r", 1) == base              # 1 and 1.0 are the same number
    for table, key, value in [("robots", "count", 3), ("robots", "spawn_box", [[0.0, 0.0], [1.0, 1.0]]),
                              ("world", "seed", 7), ("world", "duration", 10.0), ("leader", "velocity", [0.2, 0.0])]:
        assert changed(table, key, value) == base, (table, key)


@settings(max_examples=200)
@given(start=st.floats(0, 1e5), dt=st.sampled_from([0.01, 0.05, 0.1, 0.5]), world_tick=st.integers(0, 10**6),
       latency=st.floats(0, 0.4))
def test_a_wall_clock_leader_numbers_its_ticks_as_the_world_does(start, dt, world_tick, latency):
    clock = WallTicks(dt, start)
    heard = start + 3.0 + latency * dt           # the world's tick began latency × dt before we heard it
    clock.follow(world_tick, heard)
    for later in (0.0, dt, 7.3 * dt, 100 * dt):
        expected = world_tick + (later + latency * dt) / dt
        assert abs(clock.tick_at(heard + later) - expected) <= FOLLOW_SLACK + 1
    assert not clock.follow(world_tick, heard)   # in step: no re-anchoring


def test_a_run_announcement_is_bounded():
    good = Run(run=1, phase="running", mode="lockstep", tick=3, dt=0.1, timeout=2.0, robots=8, digest="ab",
               host="h", pid=1, version="0.1.0")
    assert Run.unpack(good.pack()) == good
    bads: list[dict[str, Any]] = [{"mode": "fast"}, {"phase": "paused"}, {"host": "x" * 65}, {"digest": "a\nb"},
                                  {"dt": float("nan")}, {"dt": 0.0}, {"timeout": 1e6}]
    for bad in bads:
        with pytest.raises(BadMessage):
            Run.unpack(Run(**{**good.__dict__, **bad}).pack())


HEAVY = ("scipy", "matplotlib", "mcap", "foxglove", "tqdm", "tomli_w")
BLOCK = f"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {HEAVY!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Block())
"""


def test_robot_side_verbs_load_nothing_but_zenoh_numpy_and_msgpack():
    code = ("import sys\nimport swarm.robot, swarm.leader, swarm.tools.run.status, swarm.tools.run.router\n"
            f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_without_the_full_extra_robot_verbs_run_and_the_others_say_what_is_missing():
    code = BLOCK + "from swarm.cli import main\nsys.exit(main(sys.argv[1:]))"
    for verb in ("robot", "leader", "status", "router"):
        done = subprocess.run([sys.executable, "-c", code, verb, "--help"], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
    done = subprocess.run([sys.executable, "-c", code, "sim", "diamond"], capture_output=True, text=True)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "pip install 'swarm-flocking[full]'" in done.stderr and len(done.stderr.splitlines()) == 1
