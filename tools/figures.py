"""Figures in the style of the paper's (Fig. 4-10), as PNG files, with matplotlib."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Protocol

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch

from swarm.world.engine import RunResult  # noqa: E402
from swarm.world.scenario import Circle, Obstacle, Polygon, Scenario, Wall  # noqa: E402


# What the figures read of their callers' records, as protocols: the modules that
# define them (tools/record/analyze.py, tools/studies/experiment.py) import this one.
class Recorded(Protocol):
    """A trajectory (analyze's Trajectory): t (T,) s; q, p (T, N, 2) m, m/s; q_gamma, p_gamma (T, 2)."""

    @property
    def t(self) -> np.ndarray: ...
    @property
    def q(self) -> np.ndarray: ...
    @property
    def p(self) -> np.ndarray: ...
    @property
    def q_gamma(self) -> np.ndarray: ...
    @property
    def p_gamma(self) -> np.ndarray: ...


class ExampleTrial(Protocol):
    """The trial whose paths Fig. 10 shows (experiment's Trial); delta in m, None for a trap."""

    @property
    def delta(self) -> float | None: ...
    @property
    def robots(self) -> int: ...
    @property
    def seed(self) -> int: ...


def draw_obstacles(ax: Axes, obstacles: Iterable[Obstacle]) -> None:
    for o in obstacles:
        if isinstance(o, Circle):
            ax.add_patch(CirclePatch(o.center, o.radius, color="0.55"))
        elif isinstance(o, Polygon):
            ax.add_patch(PolygonPatch(np.array(o.vertices), closed=True, color="0.55"))
        elif isinstance(o, Wall):
            ax.plot([o.start[0], o.end[0]], [o.start[1], o.end[1]], color="0.3", lw=2)


def paths(scenario: Scenario, q: np.ndarray, q_gamma: np.ndarray, path: Path, title: str) -> None:
    """Fig. 10: the path of every robot (blue) past the obstacles."""
    fig, ax = plt.subplots(figsize=(9, 4.5))
    draw_obstacles(ax, scenario.obstacles)
    for i in range(q.shape[1]):
        ax.plot(q[:, i, 0], q[:, i, 1], color="tab:blue", lw=0.7)
    ax.plot(q[0, :, 0], q[0, :, 1], "o", mfc="none", color="tab:blue", ms=4, label="start")
    ax.plot(q_gamma[:, 0], q_gamma[:, 1], "--", color="tab:red", lw=1, label="leader γ")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def experiment_figures(report: dict, example: tuple[ExampleTrial, Scenario, RunResult], out: Path) -> list[Path]:
    """Fig. 8 (pass rate), Fig. 9 (minimum distance) against delta, and Fig. 10 (paths).

    example: (trial, scenario, result) of the run whose paths Fig. 10 shows.
    """
    out.mkdir(parents=True, exist_ok=True)
    rows = report["results"]
    written = []
    # a study with the escape layer on keeps its own files beside the paper's law's
    tag = f"{report['experiment']}_escape" if report.get("escape") else report["experiment"]
    curves = (("pass_rate", "rate of robots that passed", "fig8_pass_rate"),
              ("min_distance", "minimum distance between objects [m]", "fig9_min_distance"))
    # a curve against delta needs more than one delta
    for key, label, name in curves if len({r["delta"] for r in rows}) > 1 else ():
        fig, ax = plt.subplots(figsize=(6, 4))
        for n in sorted({r["robots"] for r in rows}):
            mine = [r for r in rows if r["robots"] == n and r[f"{key}_mean"] is not None]
            ax.errorbar([r["delta"] for r in mine], [r[f"{key}_mean"] for r in mine],
                        yerr=[r[f"{key}_std"] for r in mine], marker="o", capsize=3, label=f"n = {n}")
        ax.set_xlabel("minimum distance between obstacles δ [m]")
        ax.set_ylabel(label)
        escape = f", escape {report['escape']['method']}" if report.get("escape") else ""
        ax.set_title(f"{report['experiment']}, {report['law']}{escape}, {rows[0]['trials']} trials per point")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out / f"{tag}_{name}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        written.append(path)
    trial, scenario, result = example
    path = out / f"{tag}_fig10_paths.png"
    gap = "" if trial.delta is None else f"δ = {trial.delta} m, "
    escape = f", escape {report['escape']['method']}" if report.get("escape") else ""
    paths(scenario, result.q, result.q_gamma, path,
          f"paths, {gap}n = {trial.robots}, seed {trial.seed} ({report['law']}{escape})")
    written.append(path)
    return written


def escape_comparison(without: dict, with_escape: dict, out: Path) -> Path:
    """Fig. 8 and Fig. 9 of one study with the paper's law (dashed) and with the
    escape layer (solid), side by side: one PNG."""
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    curves = (("pass_rate", "rate of robots that passed (Fig. 8)"),
              ("min_distance", "minimum distance between objects [m] (Fig. 9)"))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    sizes = sorted({r["robots"] for r in with_escape["results"]} & {r["robots"] for r in without["results"]})
    for ax, (key, label) in zip(axes, curves, strict=False):
        for colour, n in zip(colours, sizes, strict=False):
            for report, style, name in ((without, "--", "paper's law"), (with_escape, "-", "escape")):
                mine = [r for r in report["results"] if r["robots"] == n and r[f"{key}_mean"] is not None]
                ax.plot([r["delta"] for r in mine], [r[f"{key}_mean"] for r in mine], style, marker="o",
                        color=colour, markersize=4, label=f"n = {n}, {name}")
        ax.set_xlabel("minimum distance between obstacles δ [m]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[1].axhline(0.4, color="grey", lw=0.8)
    axes[0].legend(fontsize=7)
    trials_without, trials_with = without["results"][0]["trials"], with_escape["results"][0]["trials"]
    fig.suptitle(f"{with_escape['experiment']}: the paper's law ({trials_without} trials per point) "
                 f"and escape {with_escape['escape']['method']} ({trials_with} trials per point)")
    fig.tight_layout()
    path = out / f"{with_escape['experiment']}_escape_comparison.png"
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def recording_figures(scenario: Scenario, traj: Recorded, closest: np.ndarray, hamiltonian: np.ndarray,
                      out: Path) -> list[Path]:
    """Fig. 4 (snapshots with interaction links), 5 (minimum distance), 6 (velocities),
    10 (paths) and the Hamiltonian, from a recorded or simulated trajectory."""
    out.mkdir(parents=True, exist_ok=True)
    r = scenario.controller.gains.r
    written = []

    fig, ax = plt.subplots(figsize=(11, 4))
    draw_obstacles(ax, scenario.obstacles)
    picks = np.linspace(0, len(traj.t) - 1, 6).round().astype(int)
    for k in picks:
        q = traj.q[k]
        close = np.linalg.norm(q[:, None] - q[None], axis=2) < r
        for i, j in zip(*np.nonzero(np.triu(close, 1)), strict=True):
            ax.plot(*q[[i, j]].T, color="tab:blue", lw=0.5, alpha=0.7)
        ax.plot(q[:, 0], q[:, 1], "o", mfc="white", color="tab:blue", ms=4)
        ax.plot(*traj.q_gamma[k], ">", color="tab:red", ms=7)
        ax.annotate(f"{traj.t[k]:.0f} s", (q[:, 0].mean(), q[:, 1].max() + 0.3), ha="center", fontsize=8)
    low, high = traj.q[picks, :, 1].min(), traj.q[picks, :, 1].max()
    ax.set_ylim(low - 0.6, high + 1.0)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("snapshots (o robots, > leader γ; lines: pairs closer than r)")
    fig.tight_layout()
    written.append(out / "fig4_snapshots.png")
    fig.savefig(written[-1], dpi=130)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(traj.t[1:], closest[1:], lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("minimum distance [m]")
    ax.set_title("minimum distance from a robot to any object")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(out / "fig5_min_distance.png")
    fig.savefig(written[-1], dpi=130)
    plt.close(fig)

    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    for axis, name, ax in ((0, "x", axes[0]), (1, "y", axes[1])):
        mean = traj.p[:, :, axis].mean(axis=1)
        std = traj.p[:, :, axis].std(axis=1, ddof=1)
        ax.plot(traj.t, mean, color="tab:blue", label="mean of robots")
        ax.plot(traj.t, mean + std, "-.", color="tab:blue", lw=0.8, label="± 1 std")
        ax.plot(traj.t, mean - std, "-.", color="tab:blue", lw=0.8)
        ax.plot(traj.t, traj.p_gamma[:, axis], "--", color="tab:red", label="leader γ")
        ax.set_ylabel(f"velocity {name} [m/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("t [s]")
    fig.tight_layout()
    written.append(out / "fig6_velocity.png")
    fig.savefig(written[-1], dpi=130)
    plt.close(fig)

    written.append(out / "fig10_paths.png")
    paths(scenario, traj.q, traj.q_gamma, written[-1], "paths of the robots")

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(traj.t, hamiltonian, lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("H")
    ax.set_title("Hamiltonian (eq. 22)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    written.append(out / "hamiltonian.png")
    fig.savefig(written[-1], dpi=130)
    plt.close(fig)
    return written
