"""`swarm bench footprint`: what a robot host installs and holds, against the full install.

Builds the wheel from this source tree, installs it into three fresh venvs
(nothing, the base install a robot host gets, and `[full]`), and measures
the size each install adds to its venv; then runs one robot from the light
venv and one from the full venv in the same realtime run and samples their
RSS halfway through.
"""

from __future__ import annotations

import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm.config import ConfigError
from swarm.tools.progress import BEAT_S, Progress
from swarm.tools.run.children import Children, free_port, router_argv
from swarm.tools.studies.procstat import rss_mb


def _source_root() -> Path:
    root = Path(__file__).resolve().parents[2]
    if not (root / "pyproject.toml").exists():
        raise ConfigError(f"{root}: bench footprint builds the wheel, and needs a source tree (a clone)")
    return root


def _tree_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file() and not f.is_symlink())


def _site(venv: Path) -> Path:
    return next((venv / "lib").glob("python3*/site-packages"))


def _venv(where: Path, wheel: Path | None, extra: str) -> Path:
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True, timeout=300)
    if wheel is not None:
        subprocess.run([str(where / "bin" / "pip"), "install", "-q", f"{wheel}{extra}"], check=True,
                       capture_output=True, timeout=1800)
    return where


def _robot_rss(light: Path, full: Path, logs: Path, samples: int = 5) -> dict:
    """A realtime run of 2 robots, robot 0 from the light venv and robot 1 from the full one."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    connect = ["--connect", endpoint]
    with Children(logs) as children:
        def start(name: str, venv: Path, *argv: str) -> subprocess.Popen:
            return children.command(name, [str(venv / "bin" / "swarm"), *argv])

        children.start_router(router_argv(listen=endpoint), port)   # not measured: any install's router
        world = start("world", full, "world", "faults", "--robots", "2", "--mode", "realtime", "--duration", "20",
                      *connect)
        start("leader", full, "leader", "faults", *connect)
        robots = {"light": start("robot-0", light, "robot", "--id", "0", "--scenario", "faults", *connect),
                  "full": start("robot-1", full, "robot", "--id", "1", "--scenario", "faults", *connect)}
        time.sleep(8.0)
        rss: dict[str, list[float | None]] = {name: [] for name in robots}
        for _ in range(samples):
            for name, proc in robots.items():
                rss[name].append(rss_mb(proc.pid))
            time.sleep(1.0)
        world.wait(timeout=120)
        return {name: round(statistics.median(v for v in values if v is not None), 1) for name, values in rss.items()}


def bench_footprint() -> dict:
    root = _source_root()
    bar = Progress(5, "step", "bench footprint", beat=BEAT_S)
    with bar, tempfile.TemporaryDirectory(prefix="swarm-footprint-") as tmp:
        bar.step("building the wheel from a copy of the tracked files")
        tmp_path = Path(tmp)
        source = tmp_path / "source"
        files = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True,
                               check=True).stdout.split()
        for name in files:
            if (root / name).is_file():
                (source / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(root / name, source / name)
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "wheels"),
                        str(source)], check=True, capture_output=True, timeout=600)
        wheel = next((tmp_path / "wheels").glob("swarm_flocking-*.whl"))
        bar.update()
        bar.step("a fresh venv, nothing installed")
        bare = _tree_bytes(_site(_venv(tmp_path / "bare", None, "")))
        bar.update()
        bar.step("a fresh venv with the base install")
        light = _venv(tmp_path / "light", wheel, "")
        bar.update()
        bar.step("a fresh venv with [full]")
        full = _venv(tmp_path / "full", wheel, "[full]")
        bar.update()
        sizes = {name: round((_tree_bytes(_site(venv)) - bare) / 2**20, 1) for name, venv in
                 (("light", light), ("full", full))}
        packages = {name: sorted(p.name.split("-")[0] for p in _site(venv).glob("*.dist-info"))
                    for name, venv in (("light", light), ("full", full))}
        (tmp_path / "logs").mkdir()
        bar.step("a realtime run, robot 0 from the light venv and robot 1 from the full one")
        rss = _robot_rss(light, full, tmp_path / "logs")
        bar.update()
    return {"install_mb": sizes, "robot_rss_mb": rss, "packages": packages,
            "install_ratio": round(sizes["full"] / sizes["light"], 1)}
