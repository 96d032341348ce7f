"""Bad scenario files fail with one clear line and no traceback."""

import subprocess
import sys

import pytest
from conftest import SCENARIOS

GOOD = (SCENARIOS / "diamond.toml").read_text()

CASES = {
    "unknown key": (GOOD.replace("seed = 0", "seed = 0\nspeed_of_light = 3"), "world.speed_of_light: unknown key"),
    "unknown table": (GOOD + "\n[extras]\nx = 1\n", "extras: unknown key"),
    "wrong type": (GOOD.replace("count = 20", 'count = "twenty"'), "robots.count: expected an integer"),
    "non-convex polygon": (GOOD.replace("[11.5, 0.0], [10.0, 1.5]", "[9.5, 0.0], [10.0, 1.5]"),
                           "obstacles[0].vertices: must be a convex polygon"),
    "negative radius": (GOOD.replace("radius = 0.0", "radius = -0.1"), "robots.radius: must be at least 0"),
    "count mismatch": (GOOD.replace("count = 20", "count = 3\npositions = [[0.0, 0.0], [1.0, 0.0]]"),
                       "robots.count: is 3 but positions lists 2 robots"),
    "unknown law": (GOOD.replace('law = "sakai"', 'law = "boids"'), "controller.law: must be one of"),
    "unknown escape method": (GOOD + "\n[escape]\nenabled = true\nmethod = \"teleport\"\n",
                              "escape.method: must be one of gain, circulate"),
    "escape not a switch": (GOOD + "\n[escape]\nenabled = 1\n", "escape.enabled: expected true or false"),
    "unknown escape key": (GOOD + "\n[escape]\nenabled = true\nwindow_s = 10\n", "escape.window_s: unknown key"),
    "escape window beyond memory": (GOOD + "\n[escape]\nwindow = 1e6\n", "escape.window: must be at most 1000"),
    "escape gain below 1": (GOOD + "\n[escape]\ngain = 0.5\n", "escape.gain: must be at least 1.0"),
    "escape window not finite": (GOOD + "\n[escape]\nwindow = nan\n", "escape.window: must be finite"),
    "escape not a table": ("escape = 1\n" + GOOD, "[escape] must be a table"),
    "bad point": (GOOD.replace("velocity = [0.1, 0.0]", "velocity = [0.1]"), "leader.velocity: expected [x, y]"),
    "not toml": ("[world\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_scenario_fails_with_one_line(tmp_path, case):
    text, message = CASES[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    done = subprocess.run([sys.executable, "-m", "swarm.cli", "sim", str(path), "--json"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stdout == ""
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "Traceback" not in done.stderr
    assert str(path) in lines[0] and message in lines[0], lines[0]
