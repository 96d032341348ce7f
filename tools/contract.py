"""`swarm contract`: the key space, every message's fields and the verbs, as the tables of docs/contract.md.

Rendered from the declarations themselves (swarm/keys.py, swarm/messages.py),
so the document cannot drift from the code: a test compares them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from swarm.cli import VERBS
from swarm.keys import CHANNELS, ROLES
from swarm.laws import LAWS
from swarm.messages import MESSAGES, Scan
from swarm.tools.markdown import table
from swarm.wire import Message, Struct


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--schemas", action="store_true", help="print every message's JSON schema instead")


def keys_table() -> str:
    rows = [(f"`swarm/{c.key.replace('{robot}', '{id}')}`", f"`{c.message}`", c.writer, ", ".join(c.readers),
             c.what) for c in CHANNELS]
    rows.append(("`swarm/alive/{role}/{id}`", "liveliness token", ", ".join(r for r in ROLES if ROLES[r].token),
                 ", ".join(r for r in ROLES if ROLES[r].watches), "presence of every process"))
    return table(("key", "message", "written by", "read by", "content"), rows)


def fields_table(struct: type[Struct]) -> str:
    rows = []
    for f in dataclasses.fields(struct):
        if "kind" not in f.metadata:
            continue
        required = "required" if f.metadata["absent"] is dataclasses.MISSING else "optional"
        # a | inside a table cell would end the cell
        rows.append((f"`{f.name}`", f.metadata["kind"].describe().replace("|", "\\|"), required, f.metadata["doc"]))
    return table(("field", "type", "", "meaning"), rows)


def _size(n: int) -> str:
    return f"{n // 2**20} MiB" if n >= 2**20 else f"{n // 2**10} KiB" if n >= 2**10 else f"{n} bytes"


def messages_section() -> str:
    parts = []
    for struct in (*MESSAGES.values(), Scan):
        name = (f"`{struct.TYPE}` ({struct.TITLE}, version {struct.VERSION}, at most {_size(struct.MAX_BYTES)})"
                if issubclass(struct, Message) else "`Scan` (the `scan` field of `sense`)")
        parts.append(f"### {name}\n\n{fields_table(struct)}")
    return "\n\n".join(parts)


def laws_table() -> str:
    def yes(flag: bool) -> str:
        return "yes" if flag else "no"
    return table(("law", "neighbours' velocities", "in robot processes", "laser sensing", "what"),
                 ((f"`{law.name}`", yes(law.neighbour_velocities), yes(law.robot_process), yes(law.lidar),
                   law.summary) for law in LAWS.values()))


def verbs_table() -> str:
    return table(("verb", "module", "does"), ((f"`swarm {verb}`", f"`{module}`", text)
                                              for verb, (module, text) in VERBS.items()))


def run(args: argparse.Namespace) -> int:
    if args.schemas:
        print(json.dumps({kind: cls.json_schema() for kind, cls in MESSAGES.items()}, indent=1))
        return 0
    print(f"## Keys\n\n{keys_table()}\n\n## Messages\n\n{messages_section()}\n\n## Laws\n\n{laws_table()}\n\n## Verbs\n\n{verbs_table()}")
    return 0
