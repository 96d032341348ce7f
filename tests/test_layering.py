"""Pure modules import numpy only; robot-side code never imports the world or the tools;
the installed distribution has one import package and no import cycle among the tools."""

import ast
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PURE = ["swarm.law", "swarm.scenario_keys", "swarm.escape", "swarm.escape_loop", "swarm.olfati_saber", "swarm.laws",
        "swarm.step", "swarm.limits", "swarm.law_loop", "swarm.hamiltonian",
        "swarm.gamma", "swarm.perception", "swarm.kinematics", "swarm.drive", "swarm.world.geometry",
        "swarm.world.obstacles", "swarm.world.metrics", "swarm.world.layouts", "swarm.world.raycast",
        "swarm.world.raycast_loop", "swarm.law_scalar", "swarm.limits_scalar"]
# collections.abc by its full name only: it is where typing's Callable lives now (pyupgrade's
# UP035 moves the import there); the rest of collections stays out of the pure modules.
ALLOWED = {"numpy", "math", "dataclasses", "typing", "__future__", "collections.abc"}


def _file(module: str) -> Path:
    # resolve(): through the swarm/world and swarm/tools symlinks to the folder itself.
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin is not None, f"{module} is not a module file"
    return Path(spec.origin).resolve()


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def _modules(folder: str, package: str):
    for path in sorted((ROOT / folder).rglob("*.py")):
        parts = path.relative_to(ROOT / folder).with_suffix("").parts
        yield ".".join([package, *(p for p in parts if p != "__init__")]), path


@pytest.mark.parametrize("module", PURE)
def test_pure_modules_import_numpy_only(module):
    for name in _imports(_file(module)):
        if name.startswith("swarm."):
            assert name in PURE, f"{module} imports the non-pure {name}"
        else:
            assert name in ALLOWED or name.split(".")[0] in ALLOWED, f"{module} imports {name}"


def test_robot_side_never_imports_the_world_or_the_tools():
    for path in (ROOT / "swarm").glob("*.py"):
        for name in _imports(path):
            assert not name.startswith(("swarm.world", "swarm.tools", "world", "tools")), f"{path.name} imports {name}"


def test_the_tools_have_no_import_cycle():
    graph = {module: {name for name in _imports(path) if name.startswith("swarm.tools")}
             for module, path in _modules("tools", "swarm.tools")}
    seen: set[str] = set()
    done: set[str] = set()

    def visit(module, trail):
        assert module not in seen - done, f"import cycle: {' -> '.join([*trail, module])}"
        if module in done:
            return
        seen.add(module)
        for target in graph.get(module, ()):
            visit(target, [*trail, module])
        done.add(module)

    for module in graph:
        visit(module, [])


def test_every_tools_room_says_what_it_is_for():
    for init in (ROOT / "tools").glob("*/__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc.splitlines()) == 1, f"{init} needs a one-line docstring"


def test_the_folders_install_as_one_package():
    for folder, package in (("swarm", "swarm"), ("world", "swarm.world"), ("tools", "swarm.tools"),
                            ("scenarios", "swarm.scenarios")):
        assert _file(package) == ROOT / folder / "__init__.py"


def _top_level_imports(path: Path):
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


def test_only_the_ros2_room_imports_rosbags_and_only_when_used():
    """The `[ros2]` extra is optional: nothing outside tools/ros2 imports rosbags, nothing imports
    the room at module level (swarm/cli.py imports a verb's module only when it runs; `swarm export`
    imports the ros2 exporter only for that format), and the room loads rosbags on first use."""
    for folder, package in (("swarm", "swarm"), ("world", "swarm.world"), ("tools", "swarm.tools")):
        for module, path in _modules(folder, package):
            if module.startswith("swarm.tools.ros2"):
                assert not any(n.startswith("rosbags") for n in _top_level_imports(path)), module
                continue
            assert not any(n.startswith("rosbags") for n in _imports(path)), module
            assert not any(n.startswith("swarm.tools.ros2") for n in _top_level_imports(path)), module


CLUSTER = "swarm.tools.studies.cluster"


def test_only_the_cluster_module_imports_dask_and_only_when_used():
    """The `[cluster]` extra is optional: nothing but tools/studies/cluster.py imports dask or
    distributed, it does so inside the functions that talk to a scheduler, and nothing imports
    it at module level (`swarm sweep` imports it only for --scheduler)."""
    def dask(names):
        return [n for n in names if n.split(".")[0] in ("dask", "distributed")]

    for folder, package in (("swarm", "swarm"), ("world", "swarm.world"), ("tools", "swarm.tools")):
        for module, path in _modules(folder, package):
            assert not dask(_top_level_imports(path)), module
            if module != CLUSTER:
                assert not dask(_imports(path)), module
                assert CLUSTER not in _top_level_imports(path), module


def test_a_local_sweep_loads_nothing_of_dask(tmp_path):
    """Not only the imports as written: a sweep run to its end, in a fresh interpreter."""
    sweep = tmp_path / "s.toml"
    sweep.write_text('[sweep]\nbase = "diamond"\n[set]\nworld.duration = 1.0\nrobots.count = 2\n')
    code = ("import sys\nfrom swarm.cli import main\n"
            f"assert main(['sweep', {str(sweep)!r}, '--out', {str(tmp_path / 'out')!r}, '--workers', '1']) == 0\n"
            "loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed'))\n"
            "assert not loaded, loaded\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "trials.csv").read_text().count("\n") == 2
