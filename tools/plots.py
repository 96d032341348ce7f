"""Figures in the style of the paper's (Fig. 4-10), as PNG files, with matplotlib."""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle as CirclePatch, Polygon as PolygonPatch  # noqa: E402

from world.scenario import Circle, Polygon, Scenario, Wall  # noqa: E402


def draw_obstacles(ax, obstacles) -> None:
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


def experiment_figures(report: dict, args: argparse.Namespace, out: Path) -> list[Path]:
    """Fig. 8 (pass rate), Fig. 9 (minimum distance) against delta, and Fig. 10 (paths)."""
    from tools.experiment import Trial, trial_scenario
    from world.engine import simulate

    out.mkdir(parents=True, exist_ok=True)
    rows = report["results"]
    written = []
    for key, label, name in (("pass_rate", "rate of robots that passed", "fig8_pass_rate"),
                             ("min_distance", "minimum distance between objects [m]", "fig9_min_distance")):
        fig, ax = plt.subplots(figsize=(6, 4))
        for n in sorted({r["robots"] for r in rows}):
            mine = [r for r in rows if r["robots"] == n and r[f"{key}_mean"] is not None]
            ax.errorbar([r["delta"] for r in mine], [r[f"{key}_mean"] for r in mine],
                        yerr=[r[f"{key}_std"] for r in mine], marker="o", capsize=3, label=f"n = {n}")
        ax.set_xlabel("minimum distance between obstacles δ [m]")
        ax.set_ylabel(label)
        ax.set_title(f"{report['experiment']}, {report['law']}, {rows[0]['trials']} trials per point")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        path = out / f"{report['experiment']}_{name}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        written.append(path)
    delta = 1.4 if any(abs(r["delta"] - 1.4) < 1e-9 for r in rows) else rows[0]["delta"]
    n = max(r["robots"] for r in rows)
    trial = Trial(report["experiment"], delta, n, report["seed"], report["law"], report["duration"], args.scenario)
    scenario = trial_scenario(trial)
    result = simulate(scenario)
    path = out / f"{report['experiment']}_fig10_paths.png"
    paths(scenario, result.q, result.q_gamma, path,
          f"paths, δ = {delta} m, n = {n}, seed {trial.seed} ({report['law']})")
    written.append(path)
    return written
