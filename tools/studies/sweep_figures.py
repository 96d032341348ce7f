"""A sweep's figures: a metric against one axis (mean ± std, one line per value of
another axis), and a heat map of its mean over two axes."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from swarm.tools.studies.sweep_plan import Figure, Plan

# The metrics drawn when the sweep file names no figures: the paper's Fig. 8 and 9.
DEFAULT_METRICS = ("pass_rate", "min_distance")
LABELS = {"pass_rate": "pass rate", "min_distance": "minimum distance (m)", "collisions": "collisions",
          "velocity_error": "velocity error of passed robots (m/s)",
          "position_error": "position error of passed robots (m)", "escaped": "robots that escaped"}


def default_figures(plan: Plan) -> list[Figure]:
    swept = [c for axis in plan.axes for c in axis.columns if len(axis.values) > 1]
    if not swept:
        return []
    figures = [Figure(m, swept[0], by=swept[1] if len(swept) > 1 else "") for m in DEFAULT_METRICS]
    if len(swept) > 1:
        figures += [Figure(m, swept[0], y=swept[1]) for m in DEFAULT_METRICS]
    return figures


def _order(values: list[Any]) -> list[Any]:
    """An axis's distinct values: numbers in order, anything else as first met."""
    distinct = list(dict.fromkeys(values))
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in distinct):
        return sorted(distinct)
    return distinct


def _label(value: Any) -> str:
    return "-" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def draw(plan: Plan, rows: list[dict[str, Any]], figure: Figure, out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = _order([r[figure.x] for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    if figure.y:
        ys = _order([r[figure.y] for r in rows])
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                values = [r[figure.metric] for r in rows if r[figure.x] == x and r[figure.y] == y
                          and r[figure.metric] is not None]
                if values:
                    grid[i, j] = np.mean(values)
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        fig.colorbar(image, ax=ax, label=f"{LABELS[figure.metric]}, mean")
        ax.set_xticks(range(len(xs)), [_label(x) for x in xs])
        ax.set_yticks(range(len(ys)), [_label(y) for y in ys])
        ax.set_ylabel(figure.y)
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(grid[i, j]):
                    light = grid[i, j] < np.nanmean(grid)
                    ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize=7,
                            color="white" if light else "black")
        name = f"{figure.metric}_over_{figure.x}_{figure.y}"
    else:
        groups = _order([r[figure.by] for r in rows]) if figure.by else [None]
        positions = xs if _numeric(xs) else list(range(len(xs)))
        for group in groups:
            mean, std, at = [], [], []
            for x, position in zip(xs, positions, strict=True):
                values = [r[figure.metric] for r in rows if r[figure.x] == x and r[figure.metric] is not None
                          and (not figure.by or r[figure.by] == group)]
                if values:
                    at.append(position)
                    mean.append(np.mean(values))
                    std.append(np.std(values, ddof=1) if len(values) > 1 else 0.0)
            label = f"{figure.by} = {_label(group)}" if figure.by else None
            ax.errorbar(at, mean, yerr=std, marker="o", capsize=3, label=label)
        if not _numeric(xs):
            ax.set_xticks(positions, [_label(x) for x in xs])
        if figure.by:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_ylabel(LABELS[figure.metric])
        name = f"{figure.metric}_vs_{figure.x}" + (f"_by_{figure.by}" if figure.by else "")
    ax.set_xlabel(figure.x)
    trials = len(rows)
    ax.set_title(f"{plan.name}: {LABELS[figure.metric]} ({trials} trials, {len(plan.seeds)} per cell)", fontsize=10)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / (re.sub(r"[^A-Za-z0-9_.-]", "_", name) + ".png")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
