"""Pure modules import numpy only; robot-side code never imports the world."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PURE = ["swarm/law.py", "swarm/law_loop.py", "swarm/hamiltonian.py", "swarm/gamma.py",
        "world/geometry.py", "world/obstacles.py", "world/metrics.py", "world/layouts.py",
        "swarm/perception.py", "swarm/kinematics.py", "world/raycast.py", "world/raycast_loop.py",
        "world/dynamics.py"]
ALLOWED = {"numpy", "math", "dataclasses", "typing", "__future__", "swarm", "world"}


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_numpy_only(module):
    for name in _imports(ROOT / module):
        assert name.split(".")[0] in ALLOWED, f"{module} imports {name}"
        if name.startswith(("swarm", "world")):
            target = ROOT / (name.replace(".", "/") + ".py")
            assert target.relative_to(ROOT).as_posix() in PURE, \
                f"{module} imports the non-pure {name}"


def test_swarm_package_never_imports_world():
    for path in (ROOT / "swarm").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("world", "tools")), f"{path.name} imports {name}"
