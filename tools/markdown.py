"""Markdown tables, as the commands print them for docs/ (bench, experiment, faults)."""

from __future__ import annotations

from collections.abc import Iterable


def header(head: Iterable[str], align: str = "") -> str:
    """The head row and the rule below it; align has 'r' (right) or 'l' per column, default 'l'."""
    head = list(head)
    rules = ["---:" if a == "r" else "---" for a in align.ljust(len(head), "l")]
    return f"| {' | '.join(head)} |\n|{'|'.join(rules)}|"


def row(cells: Iterable[object]) -> str:
    return f"| {' | '.join(str(c) for c in cells)} |"


def table(head: Iterable[str], rows: Iterable[Iterable[object]], align: str = "") -> str:
    return "\n".join([header(head, align), *(row(cells) for cells in rows)])
