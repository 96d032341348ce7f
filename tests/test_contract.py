"""The wire contract, written once: recorded schemas match the messages, the docs
match the declarations, and a recording keeps the scenario that ran."""

import json
import re
import subprocess
import sys

import jsonschema
import numpy as np
import pytest
from conftest import ROOT, check_against_recorded_schemas

from swarm.keys import Keys, message_type
from swarm.messages import MESSAGES, BadMessage, Command, Event, Leader, Scan, Sense, WorldState
from swarm.tools.contract import keys_table, laws_table, messages_section, verbs_table
from swarm.tools.record.analyze import analyze
from swarm.tools.record.sim_record import SimRecorder
from swarm.world.engine import simulate
from swarm.world.scenario import Overrides, load_scenario


@pytest.mark.parametrize("name, schemas", [
    ("diamond", {"swarm.Sense", "swarm.Cmd", "swarm.Leader", "swarm.State", "swarm.Event"}),   # ideal, point
    ("diamond_lidar", {"swarm.Sense", "swarm.Cmd", "swarm.Leader", "swarm.State", "swarm.Event"}),
    ("kobuki", {"swarm.Sense", "swarm.Cmd", "swarm.Leader", "swarm.State", "swarm.Event"}),   # lidar, unicycle
])
def test_every_recorded_message_is_exactly_its_recorded_schema(tmp_path, name, schemas):
    scenario = load_scenario(name, Overrides(duration=1.0))
    path = tmp_path / f"{name}.mcap"
    recorder = SimRecorder(str(path), scenario)
    try:
        simulate(scenario, recorder=recorder)
    finally:
        recorder.close()
    checked = check_against_recorded_schemas(path)
    assert set(checked) == schemas
    assert checked["swarm.Sense"] == 11 * scenario.robots.count


def test_hand_built_messages_of_every_type_and_option_validate():
    scan = Scan(start=-np.pi, increment=np.pi / 500, range_min=0.02, range_max=4.0,
                ranges=np.full(1000, 4.0, np.float32))
    messages = [
        Sense(robot=1, tick=2, time=0.2, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.ones((3, 2))),
        Sense(robot=1, tick=2, time=0.2, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.zeros((0, 2)),
              scan=scan),
        Command(robot=1, tick=2, velocity=np.zeros(2)),
        Command(robot=1, tick=2, velocity=np.zeros(2), model="unicycle", sense_stamp_ns=5),
        Leader(tick=2, time=0.2, q=np.zeros(2), p=np.zeros(2)),
        WorldState(tick=2, time=0.2, q=np.zeros((2, 2)), p=np.zeros((2, 2)), alive=np.ones(2, np.uint8),
                   drops={"id mismatch": 3}, late=np.array([1, 0]), losses=np.array([0, 2])),
        *(Event(kind=kind, tick=2, robot=1, detail={"x": 1.5}) for kind in ("joined", "finished")),
    ]
    import msgpack

    from swarm.wire import json_view
    for message in messages:
        schema = type(message).json_schema()
        jsonschema.Draft202012Validator.check_schema(schema)
        view = json_view(msgpack.unpackb(message.pack()))
        jsonschema.validate(view, schema, cls=jsonschema.Draft202012Validator)
        assert set(view) == set(schema["properties"])
        back = type(message).unpack(message.pack())
        assert back.pack() == message.pack()


def test_a_schema_refuses_what_unpack_refuses():
    """The schema is no looser than the decoder on what it can express: a wrong dtype, a missing
    field, an unknown field."""
    import msgpack

    from swarm.wire import json_view
    schema = Command.json_schema()
    raw = msgpack.unpackb(Command(robot=1, tick=2, velocity=np.zeros(2)).pack())
    for broken in ({**raw, "velocity": {**raw["velocity"], "dtype": "<f4"}},
                   {k: v for k, v in raw.items() if k != "tick"}, {**raw, "extra": 1}, {**raw, "tick": -1}):
        assert not jsonschema.Draft202012Validator(schema).is_valid(json_view(broken))
        with pytest.raises(BadMessage):
            Command.unpack(msgpack.packb(broken))


def test_the_key_table_is_the_one_the_recorder_and_runtime_use():
    keys = Keys("swarm")
    assert {message_type(keys.sense(3)), message_type(keys.cmd(0)), message_type(keys.leader),
            message_type(keys.state), message_type(keys.events), message_type(keys.run),
            message_type(keys.hello(4)), message_type(keys.hello_of("leader")),
            message_type(keys.scenario)} == set(MESSAGES)
    assert message_type(keys.alive("robot", 3)) is None
    assert keys.writes("robot", 2) == ["swarm/robot/2/cmd", "swarm/robot/2/hello"]
    assert keys.reads("robot", 2) == ["swarm/robot/2/sense", "swarm/leader", "swarm/world/run"]
    assert keys.reads("recorder", 0) == ["swarm/**"]


def test_docs_contract_has_the_tables_of_the_declarations():
    text = (ROOT / "docs" / "contract.md").read_text()
    assert keys_table() in text, "docs/contract.md: the key table is out of date (swarm contract prints it)"
    assert messages_section() in text, "docs/contract.md: the message tables are out of date (swarm contract)"
    assert laws_table() in text, "docs/contract.md: the law table is out of date (swarm contract)"
    assert verbs_table() in text, "docs/contract.md: the verb table is out of date (swarm contract)"


def test_nothing_cites_a_file_outside_the_repository():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True).stdout.split()
    if not tracked:
        pytest.skip("not a git checkout")
    for name in tracked:
        path = ROOT / name
        if path.suffix not in (".py", ".md", ".toml", ".json5", ".service", ".cfg", ".txt") or not path.is_file():
            continue
        text = path.read_text(errors="replace")
        # spelled in pieces so that this file does not match itself
        for pattern in (r"\.\./" + "shared", "design" + r"\.md", "[Ii]ssue" + r" \d"):
            found = re.search(pattern, text)
            assert found is None, f"{name} cites {found.group(0)!r}, which is not in the repository"


def test_analyze_of_an_overridden_run_reports_the_run_that_happened(tmp_path):
    path = tmp_path / "five.mcap"
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", "diamond", "--robots", "5", "--duration", "20",
                           "--record", str(path), "--json"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    metrics = json.loads(done.stdout)
    report = analyze(path)
    assert report["metrics"] == metrics
    assert metrics["robots"] == 5 and metrics["ticks"] == 200
