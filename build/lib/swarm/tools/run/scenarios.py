"""`swarm scenarios`: the built-in scenarios and fault plans, each with its one-line description.

Every verb that takes a scenario (or `swarm faults --plan`) accepts one of
these names as well as a path.
"""

from __future__ import annotations

import argparse
import json

from swarm.config import PLANS, SCENARIOS, builtins, describe


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print {scenarios: {name: description}, plans: {...}}")


def listing() -> dict[str, dict[str, str]]:
    return {kind: {name: describe(f.read_text()) for name, f in builtins(package).items()}
            for kind, package in (("scenarios", SCENARIOS), ("plans", PLANS))}


def run(args: argparse.Namespace) -> int:
    found = listing()
    if args.json:
        print(json.dumps(found))
        return 0
    for kind, entries in found.items():
        print(f"{kind}:")
        width = max(map(len, entries))
        for name, description in entries.items():
            print(f"  {name:<{width}}  {description}")
    return 0
