"""Every key of a scenario file, declared once (docs/contract.md, "Scenario files").

A key is declared with its table, type, default, bounds, choices, unit, a
line of doc and who reads it, the way swarm/wire.py declares a message field.
From this one declaration come the robot's and the world's loaders
(``Table.key`` in swarm/config.py), the table in docs/contract.md and the
JSON Schema of a scenario file (``swarm contract --scenario-schema``,
docs/scenario.schema.json). A default the robot's pure code also needs is
read here from the dataclass that holds it (swarm/law.py, swarm/escape.py,
swarm/gamma.py, swarm/limits.py, swarm/step.py); a key only the world reads
keeps its default here and world/scenario.py's dataclasses take it from
``default_of``. Rules between keys stay code; ``RULES`` says each in words.

Pure: no I/O, imports the standard library and the robot's pure modules.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarm.drive import DRIVES
from swarm.escape import METHODS as ESCAPE_METHODS
from swarm.escape import EscapeParams
from swarm.gamma import LeaderParams
from swarm.law import LawParams, c2_beta_default, c2_gamma_default
from swarm.laws import LAWS
from swarm.limits import Limits
from swarm.step import RobotSpec

# Sane limits of a scenario's numbers: far beyond any robot or arena, and
# small enough that nothing overflows on the way (a KD-tree of 1e300 m, a run
# of 1e12 s).
MAX_COORDINATE = 1e7      # m, any position in the file
MAX_LENGTH = 1e4          # m, ranges, radii, spacings, d and r
MAX_GAIN = 1e6            # the law's gains and epsilons
MAX_SPEED = 1e3           # m/s or rad/s
MAX_DT = 10.0             # s
# a shorter tick than a microsecond is a typo; a denormal one made duration / dt overflow
MIN_DT = 1e-6             # s
# More robots than this, or a longer run, is a typo, not an experiment.
MAX_ROBOTS = 100_000
MAX_DURATION = 1e7        # s, about 116 days; inf is an open-ended run
MAX_BEAMS = 100_000
MAX_SEED = 2**63 - 1      # numpy.random.default_rng takes any int; msgpack and JSON carry int64
# The escape layer keeps window / dt distances per robot (80 kB at this cap);
# a window of 10 s at dt = 0.1 s is 100.
MAX_WINDOW_TICKS = 10_000
MAX_ESCAPE_GAIN = 100.0   # multiples of c1_gamma
# Random sequential placement of disks jams at about 54.7% of the plane
# covered; past half (of the spawn box grown by half a spacing on every side,
# where the disks of robots placed in the box lie) placement would take
# forever or fail, so such a box is refused before anything starts.
MAX_COVERAGE = 0.5

SENSING_MODES = ("ideal", "lidar")
# The drive models a robot can have: swarm/drive.py's registry.
DRIVE_MODELS = tuple(DRIVES)
OBSTACLE_TYPES = ("circle", "polygon", "wall")

# Who reads a key: the world server and `swarm sim` read every key; a robot
# process and the leader process read only theirs (docs/contract.md).
WORLD = ("world",)
ROBOT = ("world", "robot")
LEADER = ("world", "leader")
EVERYONE = ("world", "robot", "leader")

KINDS = ("number", "integer", "string", "boolean", "point", "points", "box")


class Required:
    """The default of a key that must be given."""

    def __repr__(self) -> str:
        return "REQUIRED"


class Absent:
    """The default of an optional key with no value (e.g. robots.spawn_box, given positions)."""

    def __repr__(self) -> str:
        return "ABSENT"


REQUIRED = Required()
ABSENT = Absent()


@dataclass(frozen=True)
class Derived:
    """A default computed from another key of the same table, read before it."""

    text: str                       # how docs/contract.md writes it
    source: str                     # the key it is computed from
    compute: Callable[[Any], Any]


@dataclass(frozen=True)
class Key:
    """One key of a scenario table.

    kind: number (float; an integer reads as a float), integer, string,
    boolean, point ([x, y], m, within ±MAX_COORDINATE), points (an array of
    points) or box ([[xmin, ymin], [xmax, ymax]] with min < max).
    positive: the value must exceed 0 (exclusive minimum); below: it must be
    less than this (exclusive maximum); max_ticks: the maximum is this many
    ticks of world.dt (s); open_ended: inf is accepted and means no end.
    """

    table: str
    name: str
    kind: str
    default: Any
    doc: str
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    positive: bool = False
    below: float | None = None
    choices: tuple[str, ...] | None = None
    readers: tuple[str, ...] = WORLD
    max_ticks: int | None = None
    open_ended: bool = False

    def __post_init__(self) -> None:
        assert self.kind in KINDS, self.kind

    @property
    def path(self) -> str:
        return f"{self.table}.{self.name}"


def _number(table: str, name: str, default: Any, doc: str, unit: str = "", **bounds: Any) -> Key:
    return Key(table, name, "number", default, doc, unit, **bounds)


_ESCAPE = EscapeParams()
_LAW = LawParams()
_LEADER = LeaderParams()
_LIMITS = Limits()
_SPEC = RobotSpec(law="sakai", gains=_LAW)

WORLD_KEYS = (
    _number("world", "dt", _ESCAPE.dt, "the tick; must divide duration; a robot counts its escape durations in it",
            "s", minimum=MIN_DT, maximum=MAX_DT, readers=EVERYONE),
    _number("world", "duration", 300.0, "run length; inf is an open-ended run (swarm up, swarm world)", "s",
            positive=True, maximum=MAX_DURATION, open_ended=True),
    Key("world", "seed", "integer", 0, "seeds the spawn (numpy.random.default_rng(seed))", minimum=0,
        maximum=MAX_SEED),
    Key("world", "bounds", "box", _LIMITS.bounds, "the world's extent; spawn, leader and robots stay inside",
        "m", readers=ROBOT),
)

LEADER_KEYS = (
    Key("leader", "position", "point", _LEADER.position, "q_γ at t = 0", "m", readers=LEADER),
    Key("leader", "velocity", "point", _LEADER.velocity, "constant p_γ", "m/s", readers=LEADER),
    Key("leader", "waypoints", "points", _LEADER.waypoints,
        "instead of velocity: straight legs through these at speed, stopping at the last", "m", readers=LEADER),
    _number("leader", "speed", _LEADER.speed, "the speed along the waypoints", "m/s", positive=True,
            maximum=MAX_SPEED, readers=LEADER),
)

def _count_of(positions: tuple[tuple[float, float], ...]) -> Any:
    # no positions, no count to derive: count must be given
    return len(positions) or REQUIRED


ROBOTS_KEYS = (
    Key("robots", "positions", "points", (), "explicit initial positions, instead of spawn_box", "m"),
    Key("robots", "count", "integer", Derived("len(positions)", "positions", _count_of),
        "number of robots; ids 0 … N-1 in spawn order", minimum=1, maximum=MAX_ROBOTS),
    Key("robots", "spawn_box", "box", ABSENT, "where robots are placed: uniform, rejection-sampled", "m"),
    _number("robots", "min_spacing", 0.6,
            "no two robots start closer; none starts closer than max(radius, spacing/2) to an obstacle", "m",
            minimum=0.0, maximum=MAX_LENGTH),
    _number("robots", "radius", 0.0, "body radius R; 0 is a particle", "m", minimum=0.0, maximum=MAX_LENGTH),
    Key("robots", "model", "string", _SPEC.model,
        "point: double integrator, q <- q + p dt; unicycle: the Kobuki (eq. 30-32), needs lidar sensing",
        choices=DRIVE_MODELS, readers=ROBOT),
    _number("robots", "offset", _SPEC.offset, "unicycle: the controlled point l ahead of the axle", "m",
            positive=True, maximum=MAX_LENGTH, readers=ROBOT),
    _number("robots", "v_max", 0.7, "unicycle: the wheels' speed limit", "m/s", positive=True, maximum=MAX_SPEED),
    _number("robots", "omega_max", math.pi, "unicycle: the turn rate limit", "rad/s", positive=True,
            maximum=MAX_SPEED),
    _number("robots", "max_speed", _LIMITS.max_speed,
            "no robot's controlled point moves faster; the leader's speed may not exceed it", "m/s",
            positive=True, maximum=MAX_SPEED, readers=ROBOT),
)


def _gain(name: str, doc: str, default: Any = None, unit: str = "") -> Key:
    return _number("controller", name, getattr(_LAW, name) if default is None else default, doc, unit,
                   positive=True, maximum=MAX_GAIN, readers=ROBOT)


CONTROLLER_KEYS = (
    Key("controller", "law", "string", "sakai", "the flocking law (swarm/laws.py)", choices=tuple(LAWS),
        readers=ROBOT),
    _gain("eps0", "ε of the σ-norm of the γ term, eq. (14)"),
    _gain("eps1", "ε of the σ-norm of eq. (8)"),
    _gain("eps2", "the σ-norm's smoothing, eq. (8)"),
    _number("controller", "h", _LAW.h, "where the bump ρ_h starts to fall, eq. (11)", positive=True, below=1.0,
            readers=ROBOT),
    _number("controller", "r", _LAW.r, "interaction range", "m", positive=True, maximum=MAX_LENGTH, readers=ROBOT),
    _number("controller", "d", _LAW.d, "desired distance to every detected point; less than r", "m",
            positive=True, maximum=MAX_LENGTH, readers=ROBOT),
    _gain("c1_beta", "the pull/push of detected points, eq. (14)"),
    _gain("c1_gamma", "the pull towards γ, eq. (14)"),
    _gain("c2_beta", "the damping of detected points, eq. (14)",
          Derived("2 √c1_beta", "c1_beta", c2_beta_default)),
    _gain("c2_gamma", "the damping towards γ, eq. (14)", Derived("√c1_gamma", "c1_gamma", c2_gamma_default)),
)

SENSING_KEYS = (
    Key("sensing", "mode", "string", "ideal",
        "ideal: the closest point of every object within r, no occlusion (Sec. VI); "
        "lidar: a laser scan, grouped on the robot (Sec. VII)", choices=SENSING_MODES),
    Key("sensing", "beams", "integer", 1000, "beams over the field of view; 360/1000 is the paper's 0.36 deg",
        minimum=1, maximum=MAX_BEAMS),
    _number("sensing", "fov_deg", 360.0, "field of view, centred ahead", "deg", positive=True, maximum=360.0),
    _number("sensing", "range_min", 0.02, "the laser's shortest range (URG-04LX)", "m", minimum=0.0,
            maximum=MAX_LENGTH),
    _number("sensing", "range_max", 4.0, "the laser's longest range; a beam that hits nothing returns it", "m",
            positive=True, maximum=MAX_LENGTH),
    _number("sensing", "noise_std", 0.0, "Gaussian range noise on beams that hit, seeded by (seed, robot, tick)",
            "m", minimum=0.0, maximum=MAX_LENGTH),
    _number("sensing", "cluster_threshold", _SPEC.cluster_threshold,
            "consecutive returns closer than this are one object (the paper's value)", "m", positive=True,
            maximum=MAX_LENGTH, readers=ROBOT),
)

ESCAPE_KEYS = (
    Key("escape", "enabled", "boolean", _ESCAPE.enabled,
        "the deadlock escape layer (swarm/escape.py); off is the paper's law to the bit", readers=ROBOT),
    Key("escape", "method", "string", _ESCAPE.method,
        "gain: raise the pull towards γ; circulate: follow the boundary; both: gain, then circulate if still stuck",
        choices=ESCAPE_METHODS, readers=ROBOT),
    _number("escape", "window", _ESCAPE.window, "stuck: moved less than progress towards γ over this long", "s",
            positive=True, max_ticks=MAX_WINDOW_TICKS, readers=ROBOT),
    _number("escape", "far", _ESCAPE.far, "… while farther than this from γ, with a detected point on γ's side",
            "m", minimum=0.0, maximum=MAX_LENGTH, readers=ROBOT),
    _number("escape", "progress", _ESCAPE.progress, "the progress towards γ a window must make", "m",
            minimum=0.0, maximum=MAX_LENGTH, readers=ROBOT),
    _number("escape", "gain", _ESCAPE.gain, "gain: c1_γ grows to this multiple of itself", "× c1_γ", minimum=1.0,
            maximum=MAX_ESCAPE_GAIN, readers=ROBOT),
    _number("escape", "ramp", _ESCAPE.ramp, "gain: over this long", "s", positive=True,
            max_ticks=MAX_WINDOW_TICKS, readers=ROBOT),
    _number("escape", "circulation", _ESCAPE.circulation, "circulate: the push along the boundary", "m/s²",
            minimum=0.0, maximum=MAX_GAIN, readers=ROBOT),
    _number("escape", "release", _ESCAPE.release, "the escape ends this much closer to γ than it began", "m",
            minimum=0.0, maximum=MAX_LENGTH, readers=ROBOT),
    _number("escape", "detour", _ESCAPE.detour, "… or this much farther", "m", positive=True, maximum=MAX_LENGTH,
            readers=ROBOT),
    _number("escape", "timeout", _ESCAPE.timeout, "… or after this long", "s", positive=True,
            maximum=MAX_DURATION, readers=ROBOT),
)

# One table per obstacle type; `type` itself is declared in OBSTACLE_TYPE.
OBSTACLE_TYPE = Key("obstacles", "type", "string", REQUIRED, "what the obstacle is", choices=OBSTACLE_TYPES)
OBSTACLE_KEYS = {
    "circle": (Key("obstacles", "center", "point", REQUIRED, "circle: its centre", "m"),
               _number("obstacles", "radius", REQUIRED, "circle: its radius", "m", positive=True,
                       maximum=MAX_LENGTH)),
    "polygon": (Key("obstacles", "vertices", "points", REQUIRED,
                    "polygon: at least 3 vertices, strictly convex, counter-clockwise", "m"),),
    "wall": (Key("obstacles", "from", "point", REQUIRED, "wall: one end of the segment", "m"),
             Key("obstacles", "to", "point", REQUIRED, "wall: the other end", "m")),
}

# The tables of a scenario, in the order the world reads them.
TABLES: dict[str, tuple[Key, ...]] = {
    "world": WORLD_KEYS, "leader": LEADER_KEYS, "robots": ROBOTS_KEYS, "controller": CONTROLLER_KEYS,
    "sensing": SENSING_KEYS, "escape": ESCAPE_KEYS,
}
REQUIRED_TABLES = ("robots",)


def key(table: str, name: str) -> Key:
    """The declaration of table.name (e.g. key("sensing", "cluster_threshold"))."""
    found = [k for k in TABLES[table] if k.name == name]
    if not found:
        raise KeyError(f"{table}.{name}")
    return found[0]


def default_of(table: str, name: str) -> Any:
    """A declared default, for the world's dataclasses (world/scenario.py)."""
    return key(table, name).default


def read_by(table: str, reader: str) -> tuple[Key, ...]:
    """The keys of a table that this reader ("world", "robot", "leader") reads."""
    return tuple(k for k in TABLES[table] if reader in k.readers)


@dataclass(frozen=True)
class Rule:
    """A rule between keys (or within one) that the loaders check in code.

    where: the keys an error names (its message starts with one of them);
    schema: the part of docs/scenario.schema.json that says it too, merged into
    the table `where` starts with (None: only the loaders check it).
    """

    where: tuple[str, ...]
    text: str
    schema: dict[str, Any] | None = None


RULES = (
    Rule(("controller.d",), "`d < r`"),
    Rule(("sensing.range_max",), "`range_min < range_max`"),
    Rule(("world.bounds", "robots.spawn_box"),
         "a box is [[xmin, ymin], [xmax, ymax]] with xmin < xmax and ymin < ymax"),
    Rule(("world.duration",), "`duration` is a whole number of `dt`, and at most "
                              f"{MAX_DURATION:.0e} s".replace("e+0", "e") + " unless `inf`: an open-ended run, "
                              "which keeps no per-tick history (no `--out`); the schema says only > 0, since JSON "
                              "has no inf"),
    Rule(("robots.spawn_box", "robots.count"), "give `positions`, or `count` and `spawn_box`",
         {"anyOf": [{"required": ["positions"], "properties": {"positions": {"minItems": 1}}},
                    {"required": ["count", "spawn_box"]}]}),
    Rule(("robots.count",), "`count` equals the number of `positions` when both are given"),
    Rule(("robots.spawn_box",), f"the robots at `min_spacing` cover at most {MAX_COVERAGE:.0%} of the spawn box "
                                "(grown by half a spacing on every side)"),
    Rule(("leader.velocity",), "give either `velocity` or `waypoints`, not both",
         {"not": {"required": ["velocity", "waypoints"], "properties": {"waypoints": {"minItems": 1}}}}),
    Rule(("leader",), "the leader's speed (`|velocity|`, or `speed` along waypoints) is at most `robots.max_speed`"),
    Rule(("leader.position", "leader.waypoints", "robots.positions", "robots.spawn_box"),
         "every position lies within `world.bounds`"),
    Rule(("robots.model",), "the unicycle runs with lidar sensing, as the paper's Kobuki experiment does"),
    Rule(("controller.law",), "with lidar sensing, only a law that needs no robot/obstacle labels (`laser sensing` "
                              "in the law table)"),
    Rule(("robots.radius",), "lidar sensing needs `radius > 0` (a laser cannot see particles)"),
    Rule(("obstacles.vertices", "obstacles.to"),
         "a polygon has at least 3 vertices, strictly convex, counter-clockwise; a wall's ends differ"),
    Rule(("escape.window", "escape.ramp"), f"at most {MAX_WINDOW_TICKS:,} ticks of `world.dt`".replace(",", " ")),
)


# ---- the JSON Schema of a scenario file (docs/scenario.schema.json) ----

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
TABLE_DOCS = {
    "world": "the run: its tick, length, seed and extent",
    "leader": "the gamma agent (virtual leader, eq. 5)",
    "robots": "how many robots, where they start, and their drive",
    "controller": "the flocking law and its design parameters (Sec. VI)",
    "sensing": "what a robot detects: ideal closest points or a laser scan",
    "escape": "the optional deadlock escape layer",
    "obstacles": "the obstacles, one table each ([[obstacles]])",
}


def _point_schema() -> dict[str, Any]:
    return {"type": "array", "minItems": 2, "maxItems": 2,
            "items": {"type": "number", "minimum": -MAX_COORDINATE, "maximum": MAX_COORDINATE}}


def json_default(value: Any) -> Any:
    """A default as JSON (tuples become arrays), or None when it has no value of its own."""
    if isinstance(value, (Required, Absent, Derived)):
        return None
    if isinstance(value, tuple):
        return [json_default(v) for v in value]
    return value


def key_schema(k: Key) -> dict[str, Any]:
    """The JSON Schema of one key's value, its description with unit and default."""
    if k.kind == "point":
        schema = _point_schema()
    elif k.kind == "points":
        schema = {"type": "array", "items": _point_schema()}
    elif k.kind == "box":
        schema = {"type": "array", "minItems": 2, "maxItems": 2, "items": _point_schema()}
    else:
        schema = {"type": k.kind}
    if k.choices is not None:
        schema["enum"] = list(k.choices)
    if k.positive:
        schema["exclusiveMinimum"] = 0
    if k.minimum is not None:
        schema["minimum"] = k.minimum
    # an open-ended key's maximum would refuse inf, which JSON cannot spell
    if k.maximum is not None and not k.open_ended:
        schema["maximum"] = k.maximum
    if k.max_ticks is not None:
        # the loosest bound any world.dt allows; the loaders check the one of the file's dt
        schema["maximum"] = k.max_ticks * MAX_DT
    if k.below is not None:
        schema["exclusiveMaximum"] = k.below
    unit = f" ({k.unit})" if k.unit else ""
    default = json_default(k.default)
    said = (f" Default: {k.default.text}." if isinstance(k.default, Derived) else
            " Required." if k.default is REQUIRED else "" if default is None or default == [] else
            f" Default: {default}.")
    ticks = f" At most {MAX_WINDOW_TICKS} ticks of world.dt." if k.max_ticks is not None else ""
    schema["description"] = f"{k.doc}{unit}.{said}{ticks}"
    if default is not None:
        schema["default"] = default
    return schema


def _table_schema(name: str, keys: tuple[Key, ...], required: tuple[str, ...] = ()) -> dict[str, Any]:
    schema: dict[str, Any] = {"type": "object", "description": TABLE_DOCS.get(name, name),
                              "additionalProperties": False,
                              "properties": {k.name: key_schema(k) for k in keys}}
    if required:
        schema["required"] = list(required)
    rules = [rule.schema for rule in RULES if rule.schema is not None and rule.where[0].split(".")[0] == name]
    if rules:
        schema["allOf"] = rules
    return schema


def _obstacle_schema(kind: str) -> dict[str, Any]:
    keys = OBSTACLE_KEYS[kind]
    schema = _table_schema("obstacles", keys, ("type", *(k.name for k in keys if k.default is REQUIRED)))
    schema["description"] = f"a {kind}"
    schema["properties"] = {"type": {"const": kind, "description": OBSTACLE_TYPE.doc}, **schema["properties"]}
    return schema


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scenario file as TOML editors read it (Taplo,
    Even Better TOML). It says every key, type, bound and choice; the rules between
    keys it cannot say (RULES without a schema) only the loaders check."""
    properties: dict[str, Any] = {name: _table_schema(name, keys) for name, keys in TABLES.items()}
    properties["obstacles"] = {"type": "array", "description": TABLE_DOCS["obstacles"],
                               "items": {"oneOf": [_obstacle_schema(kind) for kind in OBSTACLE_TYPES]}}
    return {"$schema": SCHEMA_DIALECT, "title": "swarm scenario file",
            "description": "A scenario of the swarm runtime (docs/contract.md, \"Scenario files\"); "
                           "generated by `swarm contract --scenario-schema` from swarm/scenario_keys.py.",
            "type": "object", "additionalProperties": False, "required": list(REQUIRED_TABLES),
            "properties": properties}
