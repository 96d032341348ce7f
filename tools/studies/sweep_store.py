"""A sweep's durable record and the tables made from it.

OUT/trials.jsonl holds a header line (the plan's fingerprint) and then one
line per finished trial, appended and fsync'd as each task finishes, so a
sweep killed at any moment keeps every trial it finished; a line cut short
by the kill is dropped (and cut off) when the sweep resumes. A trial is
written once: a key already in the log is never appended again. The tidy
table (trials.csv) and the summary per cell are made from the log.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm.config import ConfigError
from swarm.tools.studies.sweep_plan import Plan, Trial
from swarm.tools.studies.trial_metrics import METRICS

LOG = "trials.jsonl"
LOG_FORMAT = "swarm-sweep-log/1"
# A trial's line is a few hundred bytes; a longer one was not written by us.
MAX_LINE_BYTES = 64 * 1024
# The log of the largest sweep (MAX_TRIALS) is about 300 MB; past this it is not a log of ours.
MAX_LOG_BYTES = 2**30


class TrialLog:
    """The finished trials of one plan in OUT/trials.jsonl, by key."""

    def __init__(self, out: Path, plan: Plan, resume: bool) -> None:
        self.path = out / LOG
        self.fingerprint = plan.fingerprint
        self.rows: dict[str, dict[str, Any]] = {}
        self.dropped = 0   # lines of the log that were not a trial of ours
        out.mkdir(parents=True, exist_ok=True)
        if self.path.exists():
            if not resume:
                raise ConfigError(f"{self.path}: a sweep was begun here; --resume continues it, or give "
                                  "another --out")
            self._read(plan)
        else:
            self._write_lines([json.dumps({"format": LOG_FORMAT, "sweep": plan.name,
                                           "fingerprint": plan.fingerprint})])
            _fsync_dir(out)

    def _read(self, plan: Plan) -> None:
        if self.path.stat().st_size > MAX_LOG_BYTES:
            raise ConfigError(f"{self.path}: larger than {MAX_LOG_BYTES // 2**20} MiB: not a sweep's log")
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):   # the last line was being written when the sweep was killed
            with open(self.path, "r+b") as f:
                f.truncate(end)
                os.fsync(f.fileno())
        lines = data[:end].splitlines()
        header = _parse(lines[0]) if lines else None
        if header is None or header.get("format") != LOG_FORMAT:
            raise ConfigError(f"{self.path}: not a sweep's log (no {LOG_FORMAT} header); give another --out")
        if header.get("fingerprint") != plan.fingerprint:
            raise ConfigError(f"{self.path}: was begun by another sweep (its base scenario, [set] or axes "
                              "differ); give another --out")
        keys = {t.key for t in plan.trials}
        for line in lines[1:]:
            row = _parse(line)
            if row is None or not isinstance(row.get("key"), str) or not _metrics(row.get("metrics")):
                self.dropped += 1
                continue
            # a trial of a value no longer swept stays in the log, out of the table
            if row["key"] in keys:
                self.rows.setdefault(row["key"], row["metrics"])

    def append(self, rows: Iterable[tuple[str, dict[str, Any]]]) -> int:
        """Write the trials not yet written; how many were new."""
        lines = []
        for key, metrics in rows:
            if key in self.rows:
                continue
            self.rows[key] = metrics
            lines.append(json.dumps({"key": key, "metrics": metrics}))
        if lines:
            self._write_lines(lines)
        return len(lines)

    def _write_lines(self, lines: Sequence[str]) -> None:
        # Ctrl-C waits until the lines are on disk (the handler runs when it is unblocked):
        # an interrupted sweep never leaves a finished trial half written.
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            with open(self.path, "ab") as f:
                f.write("".join(line + "\n" for line in lines).encode())
                f.flush()
                os.fsync(f.fileno())
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def _metrics(value: Any) -> bool:
    """Whether this is a trial's metrics: every metric, each a number or none."""
    return (isinstance(value, dict) and set(value) == set(METRICS)
            and all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in value.values()))


def _parse(line: bytes) -> dict[str, Any] | None:
    if len(line) > MAX_LINE_BYTES:
        return None
    try:
        value = json.loads(line)
    except (ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) else None


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def table(plan: Plan, finished: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The tidy table: one row per finished trial, in the plan's order."""
    return [_row(plan, t, finished[t.key]) for t in plan.trials if t.key in finished]


def _row(plan: Plan, trial: Trial, metrics: dict[str, Any]) -> dict[str, Any]:
    return {"trial": trial.index, **dict(zip(plan.columns, trial.cells, strict=True)), "seed": trial.seed,
            **{m: metrics[m] for m in METRICS}}


def summary(plan: Plan, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell (every axis value): the trials, and each metric's mean, std, min and max
    over the trials where it has a value (an error has none when no robot passed)."""
    groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[c] for c in plan.columns), []).append(row)
    out = []
    for cells, group in groups.items():
        cell: dict[str, Any] = {**dict(zip(plan.columns, cells, strict=True)), "trials": len(group)}
        for m in METRICS:
            values = [r[m] for r in group if r[m] is not None]
            cell[f"{m}_mean"] = float(np.mean(values)) if values else None
            cell[f"{m}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else (0.0 if values else None)
            cell[f"{m}_min"] = float(np.min(values)) if values else None
            cell[f"{m}_max"] = float(np.max(values)) if values else None
        out.append(cell)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)


def write_csv(path: Path, rows: list[dict[str, Any]], columns: Sequence[str]) -> None:
    """A CSV (floats as Python's shortest round-trip repr; None as an empty cell), written
    beside and renamed into place, so a reader never sees half a table."""
    part = path.with_name(path.name + ".part")
    with open(part, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row[c]) for c in columns])
    os.replace(part, path)


def write_json(path: Path, value: Any) -> None:
    part = path.with_name(path.name + ".part")
    part.write_text(json.dumps(value, indent=1) + "\n")
    os.replace(part, path)
