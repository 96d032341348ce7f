"""Robot ids read from keys are ASCII digits as the runtime writes them: "³" and "٣"
pass str.isdigit(), and int() reads "٣" (and "03") as 3, so a key of no robot
could stand for robot 3. Pure parsing, then a real world on a real router."""

from __future__ import annotations

import json
import time

import pytest
from processes import Watch, alive, observer, swarm_up

from swarm.keys import MAX_ID_DIGITS, Keys, message_type, robot_id

KEYS = Keys()
# Digits of other scripts that str.isdigit() accepts: Arabic-Indic three, superscript
# three, fullwidth three, Devanagari three; and ASCII ids the runtime never writes.
NOT_IDS = ["٣", "³", "３", "३", "03", "00", "", "-3", "+3", " 3", "3 ", "1" * (MAX_ID_DIGITS + 1), "9" * 5000]


@pytest.mark.parametrize("text", NOT_IDS)
def test_a_key_part_that_is_not_an_ascii_id_is_no_robot(text):
    assert robot_id(text) is None
    assert KEYS.robot_of(f"swarm/robot/{text}/cmd") is None
    assert KEYS.alive_robot(f"swarm/alive/robot/{text}") is None
    assert message_type(f"swarm/robot/{text}/cmd") is None


@pytest.mark.parametrize("robot", [0, 3, 10, 99_999])
def test_the_ids_the_runtime_writes_read_back(robot):
    assert robot_id(str(robot)) == robot
    assert KEYS.robot_of(KEYS.cmd(robot)) == robot
    assert KEYS.alive_robot(KEYS.alive("robot", robot)) == robot
    assert message_type(KEYS.sense(robot)) == "sense"


@pytest.mark.integration
def test_a_token_of_robot_arabic_three_does_not_make_the_world_lose_robot_3(tmp_path):
    """`swarm up --open`: a peer declares and undeclares liveliness tokens whose id is "٣",
    "³" or "03". The world takes none for robot 3 (before: "٣" and "03" made it declare
    robot 3 lost and stop it, "³" raised in the world's token callback); every process
    stays, the run ends exit 0 with no loss."""
    metrics = tmp_path / "metrics.json"
    with swarm_up(tmp_path, "faults", "--open", "--robots", "4", "--mode", "realtime", "--duration", "6",
                  "--metrics", str(metrics)) as up:
        pids = up.pids()
        with observer(up) as session:
            watch = Watch(session)
            watch.until_tick(5)
            for text in ("٣", "³", "03"):
                token = session.liveliness().declare_token(f"swarm/alive/robot/{text}")
                time.sleep(0.3)
                token.undeclare()
                time.sleep(0.3)
            assert all(alive(pid) for pid in pids.values())
            code, _, stderr = up.wait(timeout=120)
    assert code == 0, stderr
    assert not watch.kinds("lost"), watch.events
    runtime = json.loads(metrics.read_text())["runtime"]
    assert "Traceback" not in up.log("world")
    assert runtime["expected_commands"] == 4 * 60, runtime
