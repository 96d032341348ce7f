"""Every key of a sweep file (`swarm sweep FILE.toml`), declared once.

A sweep file has three tables: [sweep] (what to run: the base scenario,
the seeds, the batch of trials per task), [set] (scenario keys fixed for
every trial) and [axes] (scenario keys with a list of values each; the
trials are their product times the seeds). [set] and [axes] take any key of
swarm/scenario_keys.py, plus the obstacle layout family of the paper's
study (OBSTACLE_LAYOUT_KEYS), which stands in for a scenario's [[obstacles]].
The declarations are those of the scenario keys (swarm.scenario_keys.Key),
so the loader (swarm.config.Table.key) gives the same one-line errors and
docs/experiments.md's table comes from here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from swarm.scenario_keys import MAX_LENGTH, MAX_SEED, REQUIRED, SCHEMA_DIALECT, TABLES, Key, key_schema

# More than this is a typo, not a study: the paper's whole Fig. 8/9 is 3300.
MAX_TRIALS = 1_000_000
MAX_SEEDS = 100_000
MAX_AXIS_VALUES = 10_000
MAX_BATCH = 4096
MAX_FIGURES = 64

SWEEP_KEYS = (
    Key("sweep", "base", "string", REQUIRED, "the base scenario: a built-in name (swarm scenarios) or a path; "
        "a relative path is relative to the sweep file"),
    Key("sweep", "name", "string", "", "names the sweep in progress lines and figures (default: the file's stem)"),
    Key("sweep", "description", "string", "", "one line on what the sweep asks"),
    Key("sweep", "seeds", "integer", 1, "K: trials per cell, with world.seed = first_seed … first_seed + K - 1 "
        "(the spawn and, for random layouts, the layout)", minimum=1, maximum=MAX_SEEDS),
    Key("sweep", "first_seed", "integer", 0, "the first trial's world.seed", minimum=0, maximum=MAX_SEED),
    Key("sweep", "batch", "integer", 64, "trials per task (a process-pool job, or a Dask task); a finished "
        "task's trials are written at once", minimum=1, maximum=MAX_BATCH),
)

LAYOUTS = ("scenario", "lattice", "random")
OBSTACLE_LAYOUT_KEYS = (
    Key("obstacles", "layout", "string", "scenario",
        "scenario: the base scenario's [[obstacles]]; lattice: the paper's Fig. 7 lattice "
        "(swarm/world/layouts.py); random: 15 circles drawn from the trial's seed", choices=LAYOUTS),
    Key("obstacles", "gap", "number", 1.4, "lattice: every gap; random: the least gap (the paper's δ)", "m",
        positive=True, maximum=MAX_LENGTH),
)

# A figure the sweep draws: a metric against one axis (lines, one per value
# of `by`), or a heat map of its mean over two (`x` and `y`).
FIGURE_KEYS = (
    Key("figures", "metric", "string", REQUIRED, "a metric of tools/studies/trial_metrics.py"),
    Key("figures", "x", "string", REQUIRED, "an axis of the sweep, along x"),
    Key("figures", "y", "string", "", "an axis along y: a heat map of the metric's mean"),
    Key("figures", "by", "string", "", "an axis: one line per value (not with y)"),
)

TABLE_DOCS = {
    "sweep": "what to run",
    "set": "scenario keys fixed for every trial, as `table.key = value`",
    "axes": "scenario keys swept, as `table.key = [values]`, or a table as `table = [{key = value, …}, …]` "
            "(several keys that change together)",
    "figures": "the figures to draw ([[figures]]); default: each metric against the first axis, and a heat map "
               "over the first two",
}


def layout_key(name: str) -> Key:
    found = [k for k in OBSTACLE_LAYOUT_KEYS if k.name == name]
    if not found:
        raise KeyError(f"obstacles.{name}")
    return found[0]


def _bounds(k: Key) -> str:
    if k.choices:
        return ", ".join(f"`{c}`" for c in k.choices)
    def number(x: float) -> str:
        return str(int(x)) if float(x).is_integer() else f"{x:g}"

    low = "> 0" if k.positive else f"≥ {number(k.minimum)}" if k.minimum is not None else ""
    high = f"≤ {number(k.maximum)}" if k.maximum is not None else ""
    return ", ".join(b for b in (low, high) if b) or "-"


def docs_table() -> str:
    """The keys of a sweep file as docs/experiments.md shows them (a test keeps the two equal)."""
    from swarm.tools.markdown import table

    def default(k: Key) -> str:
        return "required" if k.default is REQUIRED else f"`{k.default!r}`".replace("'", '"')

    rows = [(f"`{k.path}`", k.kind, default(k), _bounds(k), k.doc + (f" ({k.unit})" if k.unit else ""))
            for k in (*SWEEP_KEYS, *OBSTACLE_LAYOUT_KEYS, *FIGURE_KEYS)]
    return table(("key", "type", "default", "bounds", "what it is"), rows)


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a sweep file, for TOML editors (`swarm sweep --schema`).
    [set] and [axes] take the scenario's keys as swarm/scenario_keys.py declares them."""
    scenario = {**TABLES, "obstacles": OBSTACLE_LAYOUT_KEYS}

    def tables(value: Callable[[Key], dict[str, Any]], table_axis: bool) -> dict[str, Any]:
        properties: dict[str, Any] = {}
        for name, keys in scenario.items():
            one = {"type": "object", "additionalProperties": False,
                   "properties": {k.name: value(k) for k in keys}}
            if table_axis and name != "obstacles":
                properties[name] = {"anyOf": [one, {"type": "array", "minItems": 1, "items": {
                    "type": "object", "minProperties": 1, "additionalProperties": False,
                    "properties": {k.name: key_schema(k) for k in keys}}}]}
            else:
                properties[name] = one
        return {"type": "object", "additionalProperties": False, "properties": properties}

    def axis(k: Key) -> dict[str, Any]:
        return {"type": "array", "minItems": 1, "maxItems": MAX_AXIS_VALUES, "items": key_schema(k)}

    def table(keys: tuple[Key, ...], doc: str) -> dict[str, Any]:
        return {"type": "object", "description": doc, "additionalProperties": False,
                "properties": {k.name: key_schema(k) for k in keys},
                "required": [k.name for k in keys if k.default is REQUIRED]}

    return {"$schema": SCHEMA_DIALECT, "title": "swarm sweep file",
            "description": "A sweep of `swarm sweep` (docs/experiments.md, \"Sweeps\"); generated from "
                           "tools/studies/sweep_keys.py.",
            "type": "object", "additionalProperties": False, "required": ["sweep"],
            "properties": {"sweep": table(SWEEP_KEYS, TABLE_DOCS["sweep"]),
                           "set": {**tables(key_schema, False), "description": TABLE_DOCS["set"]},
                           "axes": {**tables(axis, True), "description": TABLE_DOCS["axes"]},
                           "figures": {"type": "array", "maxItems": MAX_FIGURES, "description": TABLE_DOCS["figures"],
                                       "items": table(FIGURE_KEYS, "a figure")}}}
