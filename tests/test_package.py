"""The built wheel, installed into a fresh venv and run from outside the clone."""

import json
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import ROOT

pytestmark = pytest.mark.integration


def _run(env_bin: Path, cwd: Path, *argv: str) -> str:
    done = subprocess.run([str(env_bin / "swarm"), *argv], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"swarm {' '.join(argv)}: {done.stderr[-2000:]}"
    return done.stdout


def test_the_wheel_alone_runs_every_built_in_job(tmp_path):
    # Built from a copy of the tracked files: setuptools writes build/ into the source tree.
    source = tmp_path / "source"
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for name in files:
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(source)],
                   check=True, capture_output=True, timeout=600)
    wheel = next(wheels.glob("swarm_flocking-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    bin_dir = venv / "bin"
    subprocess.run([str(bin_dir / "pip"), "install", "-q", "--no-deps", str(wheel)], check=True,
                   capture_output=True, timeout=600)
    # The dependencies come from this environment's site-packages, without its
    # .pth files (so not the editable install of the clone).
    fresh_site = next((venv / "lib").glob("python3*/site-packages"))
    (fresh_site / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    top = sorted(p.name for p in fresh_site.iterdir() if not p.name.endswith((".dist-info", ".pth", "-info")))
    assert "swarm" in top and "tools" not in top and "world" not in top and "scenarios" not in top, top

    work = tmp_path / "elsewhere"
    work.mkdir()
    located = subprocess.run([str(bin_dir / "python"), "-c", "import swarm, swarm.world; print(swarm.__file__)"],
                             cwd=work, capture_output=True, text=True, check=True).stdout
    assert str(fresh_site) in located, located
    assert json.loads(_run(bin_dir, work, "sim", "diamond", "--json", "--duration", "30"))["robots"] == 20
    sim = _run(bin_dir, work, "sim", "kobuki", "--duration", "5", "--record", "k.mcap", "--json")
    report = json.loads(_run(bin_dir, work, "analyze", "k.mcap", "--json"))
    assert report["metrics"] == json.loads(sim)
    study = json.loads(_run(bin_dir, work, "experiment", "lattice", "--delta", "2.0", "--robots", "1",
                            "--trials", "1", "--json", "--workers", "1"))
    assert study["results"][0]["trials"] == 1
    assert "robots" in _run(bin_dir, work, "bench", "engine", "--robots", "20", "--repeats", "1")
    assert "diamond" in _run(bin_dir, work, "scenarios")
