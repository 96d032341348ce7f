"""`swarm contract`: the key space, every message's fields, the scenario keys and the verbs,
as the tables of docs/contract.md; `--scenario-schema` prints docs/scenario.schema.json.

Rendered from the declarations themselves (swarm/keys.py, swarm/messages.py,
swarm/scenario_keys.py), so the document cannot drift from the code: a test compares them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from typing import Any

from swarm.cli import VERBS
from swarm.keys import CHANNELS, ROLES
from swarm.laws import LAWS
from swarm.messages import MESSAGES, Scan
from swarm.scenario_keys import (
    MAX_COORDINATE,
    MAX_SEED,
    MAX_WINDOW_TICKS,
    OBSTACLE_KEYS,
    OBSTACLE_TYPE,
    OBSTACLE_TYPES,
    RULES,
    TABLES,
    Absent,
    Derived,
    Key,
    Required,
    json_schema,
)
from swarm.tools.markdown import table
from swarm.wire import Message, Struct


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--schemas", action="store_true", help="print every message's JSON schema instead")
    parser.add_argument("--scenario-schema", action="store_true",
                        help="print the JSON Schema of a scenario file instead (docs/scenario.schema.json)")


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


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if value == MAX_SEED and isinstance(value, int):
        return "2^63 − 1"
    if isinstance(value, (int, float)) and abs(value) >= 1e4 and float(value).is_integer():
        return f"{value:.0e}".replace("e+0", "e").replace("e+", "e")
    if isinstance(value, float):
        return "π" if value == math.pi else f"{value:g}"
    if isinstance(value, tuple):
        return f"[{', '.join(_value(v) for v in value)}]"
    if isinstance(value, str):
        return f'"{value}"'
    return str(value)


def _default(value: Any) -> str:
    if isinstance(value, Derived):
        return value.text
    if isinstance(value, Required):
        return "required"
    if isinstance(value, Absent):
        return "—"
    return _value(value)


_KIND_NAMES = {"number": "number", "integer": "integer", "string": "string", "boolean": "true/false",
               "point": "[x, y]", "points": "[[x, y], …]", "box": "[[xmin, ymin], [xmax, ymax]]"}


def _bounds(k: Key) -> str:
    parts = []
    if k.choices is not None:
        parts.append(", ".join(f"`{c}`" for c in k.choices))
    if k.positive and k.below is not None:
        parts.append(f"in (0, {_value(k.below)})")
    elif k.positive:
        parts.append("> 0")
    if k.minimum is not None:
        parts.append(f"≥ {_value(k.minimum)}")
    if k.maximum is not None:
        parts.append(f"≤ {_value(k.maximum)}" + (" or inf" if k.open_ended else ""))
    if k.max_ticks is not None:
        parts.append(f"≤ {MAX_WINDOW_TICKS} ticks")
    if k.kind in ("point", "points", "box"):
        parts.append(f"within ±{_value(MAX_COORDINATE)}")
    return ", ".join(parts)


def _row(table: str, k: Key) -> tuple[str, ...]:
    # a | inside a table cell would end the cell
    return (table, f"`{k.name}`", _KIND_NAMES[k.kind], _default(k.default), _bounds(k), k.unit,
            ", ".join(k.readers), k.doc.replace("|", "\\|"))


def scenario_table() -> str:
    """Every key of a scenario file (swarm/scenario_keys.py), one row each."""
    rows: list[tuple[str, ...]] = []
    for name, keys in TABLES.items():
        rows.extend(_row(f"`[{name}]`" if i == 0 else "", k) for i, k in enumerate(keys))
    rows.append(_row("`[[obstacles]]`", OBSTACLE_TYPE))
    for kind in OBSTACLE_TYPES:
        rows.extend(_row("", k) for k in OBSTACLE_KEYS[kind])
    return table(("table", "key", "type", "default", "bounds", "unit", "read by", "meaning"), rows)


def scenario_rules() -> str:
    """The rules between keys the loaders check in code (swarm/scenario_keys.py RULES)."""
    return "\n".join(f"* {', '.join(f'`{w}`' for w in rule.where)}: {rule.text}"
                      + (" (the schema says it too)" if rule.schema is not None else "") for rule in RULES)


def laws_table() -> str:
    def yes(flag: bool) -> str:
        return "yes" if flag else "no"
    return table(("law", "neighbours' velocities", "in robot processes", "laser sensing", "what"),
                 ((f"`{law.name}`", yes(law.neighbour_velocities), yes(law.robot_process), yes(law.lidar),
                   law.summary) for law in LAWS.values()))


def ros2_topics_table() -> str:
    """The ROS 2 topics (tools/ros2/topics.py) as docs/ros2.md shows them."""
    from swarm.tools.ros2 import topics  # the ROS 2 room only when asked for (tests/test_layering.py)

    def bound(t: topics.Topic) -> str:
        rate = f"{t.per_tick} a tick" if topics.BRIDGE in t.readers else f"{t.max_hz:g} a second"
        size = f"{t.max_bytes:,} bytes"
        return f"{size}; {rate}" if set(t.readers) - {topics.RECORDER} else size

    rows = [(f"`{t.topic.replace('{robot}', '<i>') or '(any other)'}`", f"`{t.ros_type}`" if t.ros_type else "",
             ", ".join(t.writers), ", ".join(t.readers), "tick" if t.pace == topics.TICK else f"{t.pace:g} Hz",
             bound(t), t.what) for t in (*topics.TOPICS, topics.OTHER)]
    return table(("topic", "type", "written by", "read by", "pace", "a reader takes at most", "content"), rows)


def verbs_table() -> str:
    return table(("verb", "module", "does"), ((f"`swarm {verb}`", f"`{module}`", text)
                                              for verb, (module, text) in VERBS.items()))


def scenario_schema_text() -> str:
    """docs/scenario.schema.json as it must read, byte for byte."""
    return json.dumps(json_schema(), indent=1, ensure_ascii=False) + "\n"


def run(args: argparse.Namespace) -> int:
    if args.schemas:
        print(json.dumps({kind: cls.json_schema() for kind, cls in MESSAGES.items()}, indent=1))
        return 0
    if args.scenario_schema:
        print(scenario_schema_text(), end="")
        return 0
    print(f"## Keys\n\n{keys_table()}\n\n## Messages\n\n{messages_section()}\n\n## Scenario keys\n\n"
          f"{scenario_table()}\n\n{scenario_rules()}\n\n## Laws\n\n{laws_table()}\n\n## Verbs\n\n{verbs_table()}\n\n"
          f"## ROS 2 topics\n\n{ros2_topics_table()}")
    return 0
