"""How a wire message is declared once and everything else is derived from it.

A message is a frozen dataclass whose fields are declared with ``wire(kind,
doc)``; ``kind`` says the field's type, unit and limits. From that one
declaration come ``pack()`` (a msgpack map), ``unpack()`` (decoding and
every check a receiver relies on, raising ``BadMessage`` with a short reason
that names the drop counter) and ``json_schema()`` (the JSON schema written
into recordings). docs/contract.md describes the format.

Numeric arrays travel as raw little-endian bytes with their dtype and shape.
Schemas describe the message's *JSON view*: its msgpack map with every
binary value written as a base64 string (``json_view``), since JSON has no
bytes.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import math
import time
from typing import Any, ClassVar, Self

import msgpack
import numpy as np

# Bigger arrays than this are refused before they are allocated: a scan of
# 100k beams or 10k robots is far beyond any scenario we run.
MAX_ELEMENTS = 1 << 20
# msgpack decoding limits of every message: strings and containers this
# size are far beyond any field's (a map of drop reasons, a metrics map).
MAX_TEXT = 4096
MAX_ITEMS = 1024
# Nesting of a free-form map (an event's detail): anything deeper is refused, so no
# consumer that walks it (json.dumps, a log line) can run out of stack.
MAX_DEPTH = 8
DTYPES = {"<f8": np.float64, "<f4": np.float32, "|u1": np.uint8, "<i8": np.int64, "<u4": np.uint32}
SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_NUMPY_DTYPES = {name: np.dtype(t) for name, t in DTYPES.items()}
_ARRAY_KEYS = {"dtype", "shape", "data"}


class BadMessage(ValueError):
    """A message a receiver must drop; ``reason`` names the drop counter."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def now_ns() -> int:
    return time.time_ns()


# ---- field kinds: encode, decode (with checks), schema ----

class Kind:
    """One field's type on the wire."""

    def encode(self, value: Any) -> Any:
        return value

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> Any:
        raise NotImplementedError

    def schema(self) -> dict:
        raise NotImplementedError

    def describe(self) -> str:
        """Type, unit and limits in a few words, for docs/contract.md."""
        raise NotImplementedError

    def fast(self, v: str) -> tuple[str, str] | None:
        """(condition, value): Python expressions over the wire value named v, for the decoder
        made from a declaration (``_fast_decoder``): where the condition holds, decode(v) would
        return value without raising; None if this kind has none (decode runs)."""
        return None

    def identity(self) -> bool:
        """Whether encode returns its value as it is (the encoder made from a declaration
        then writes the value itself)."""
        return type(self).encode is Kind.encode


def _not_bool(value: Any, name: str) -> None:
    if isinstance(value, bool):
        raise BadMessage("bad field", f"{name} is a bool")


@dataclasses.dataclass(frozen=True)
class Int(Kind):
    minimum: int = 0

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> int:
        if type(value) is int and value >= self.minimum:   # what a well-formed message holds: no more checks
            return value
        _not_bool(value, name)
        if not isinstance(value, int):
            raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
        if value < self.minimum:
            raise BadMessage("bad field", f"{name} is below {self.minimum}")
        return value

    def schema(self) -> dict:
        return {"type": "integer", "minimum": self.minimum}

    def fast(self, v: str) -> tuple[str, str]:
        return f"type({v}) is int and {v} >= {self.minimum!r}", v

    def describe(self) -> str:
        return f"integer ≥ {self.minimum}"


@dataclasses.dataclass(frozen=True)
class Real(Kind):
    unit: str = ""
    positive: bool = False

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> float:
        if type(value) is float and math.isfinite(value) and (value > 0.0 or not self.positive):
            return value   # what a well-formed message holds: no more checks
        _not_bool(value, name)
        if isinstance(value, int):
            value = float(value)
        if not isinstance(value, float):
            raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
        if not math.isfinite(value):
            raise BadMessage("not finite", name)
        if self.positive and not value > 0.0:
            raise BadMessage("bad field", f"{name} must be positive")
        return value

    def schema(self) -> dict:
        return {"type": "number", **({"exclusiveMinimum": 0} if self.positive else {})}

    def fast(self, v: str) -> tuple[str, str]:
        return f"type({v}) is float and isfinite({v}){f' and {v} > 0.0' if self.positive else ''}", v

    def describe(self) -> str:
        return f"finite number{' > 0' if self.positive else ''}{f', {self.unit}' if self.unit else ''}"


@dataclasses.dataclass(frozen=True)
class Text(Kind):
    choices: tuple[str, ...]

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> str:
        if not isinstance(value, str):
            raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
        if value not in self.choices:
            raise BadMessage("bad field", f"unknown {name} {value!r}")
        return value

    def schema(self) -> dict:
        return {"type": "string", "enum": list(self.choices)}

    def fast(self, v: str) -> tuple[str, str]:
        return f"type({v}) is str and {v} in {frozenset(self.choices)!r}", v

    def describe(self) -> str:
        return "one of " + ", ".join(f"`{c}`" for c in self.choices)


@dataclasses.dataclass(frozen=True)
class Label(Kind):
    """A short free-form string (a host name, a version, a digest): printable, at most max_len characters."""

    max_len: int = 64

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> str:
        if not isinstance(value, str):
            raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
        if len(value) > self.max_len or not value.isprintable():
            raise BadMessage("bad field", f"{name} is not a printable string of at most {self.max_len} characters")
        return value

    def schema(self) -> dict:
        return {"type": "string", "maxLength": self.max_len}

    def describe(self) -> str:
        return f"string of at most {self.max_len} characters"


@dataclasses.dataclass(frozen=True)
class Counts(Kind):
    """A map of names to counts (str -> int ≥ 0)."""

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> dict[str, int]:
        if not isinstance(value, dict) or not all(
                isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) and v >= 0
                for k, v in value.items()):
            raise BadMessage("bad field", f"{name} is not a map of counts")
        return value

    def schema(self) -> dict:
        return {"type": "object", "additionalProperties": {"type": "integer", "minimum": 0}}

    def describe(self) -> str:
        return "map of string to integer ≥ 0"


def _depth(value: Any) -> int:
    """How deep maps and lists nest in value (1 for a flat map), without recursion,
    stopping as soon as it passes MAX_DEPTH."""
    deepest, todo = 0, [(value, 1)]
    while todo:
        item, depth = todo.pop()
        deepest = max(deepest, depth)
        if deepest > MAX_DEPTH:
            break
        children = item.values() if isinstance(item, dict) else item
        todo.extend((c, depth + 1) for c in children if isinstance(c, (dict, list, tuple)))
    return deepest


@dataclasses.dataclass(frozen=True)
class Map(Kind):
    """A free-form map (msgpack-able values)."""

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> dict[Any, Any]:
        if not isinstance(value, dict):
            raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
        if _depth(value) > MAX_DEPTH:
            raise BadMessage("too deep", f"{name} nests deeper than {MAX_DEPTH}")
        return value

    def schema(self) -> dict:
        return {"type": "object"}

    def describe(self) -> str:
        return "map"


@dataclasses.dataclass(frozen=True)
class Array(Kind):
    """A numeric array: dtype is exact; in shape an int is fixed, None any length,
    and a name (e.g. "N") must be the same length wherever the message uses it."""

    dtype: str
    shape: tuple[int | str | None, ...]
    unit: str = ""
    finite: bool = True

    def encode(self, value: np.ndarray) -> dict:
        # an array of the right dtype already is written as it is (tobytes is C order):
        # no conversion call for the one command a robot sends per tick
        a = value if type(value) is np.ndarray and value.dtype is _NUMPY_DTYPES[self.dtype] \
            else np.ascontiguousarray(value, dtype=DTYPES[self.dtype])
        return {"dtype": self.dtype, "shape": list(a.shape), "data": a.tobytes()}

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> np.ndarray:
        # Every robot decodes three of these per tick and the world one per command:
        # plain loops and comparisons, no generator or numpy call that a few elements
        # do not need (docs/benchmarks.md, "Runtime").
        if type(value) is not dict or value.keys() != _ARRAY_KEYS:
            if not isinstance(value, dict) or value.keys() != _ARRAY_KEYS:
                raise BadMessage("bad field", f"{name} is not an array")
        if value["dtype"] != self.dtype:
            raise BadMessage("bad field", f"{name} dtype {value['dtype']!r}, expected {self.dtype}")
        shape = value["shape"]
        if type(shape) is not list or len(shape) != len(self.shape):
            raise BadMessage("bad field", f"{name} shape {shape!r}, expected {self.shape}")
        for d in shape:
            if type(d) is not int or d < 0:
                raise BadMessage("bad field", f"{name} shape {shape!r}, expected {self.shape}")
        count = math.prod(shape)
        if count > MAX_ELEMENTS:
            raise BadMessage("too large", f"{name} has {count} elements")
        for d, want in zip(shape, self.shape, strict=True):
            if type(want) is str:
                want = dims.setdefault(want, d)
            if want is not None and d != want:
                raise BadMessage("bad field", f"{name} shape {shape!r}, expected {self.shape}")
        data = value["data"]
        dtype = _NUMPY_DTYPES[self.dtype]
        if type(data) is not bytes or len(data) != count * dtype.itemsize:
            raise BadMessage("bad field", f"{name} size does not match its shape")
        a = np.frombuffer(data, dtype=dtype)
        if self.finite and dtype.kind == "f" and not _finite(a):
            raise BadMessage("not finite", name)
        return a if len(shape) == 1 else a.reshape(shape)

    def fast(self, v: str) -> tuple[str, str] | None:
        """A well-formed array: a map of exactly dtype, shape and data, each dimension an int
        (the declared one, or any ≥ 0 where the declaration says None or a name), the data
        as long as the shape says, within MAX_ELEMENTS, finite where it must be; a named
        dimension ("N") the length the message's first array of that name gave it (kept in
        the decoder's `dims`, as decode keeps it)."""
        sh, dims = f"{v}_shape", []
        cond = [f"type({v}) is dict", f"len({v}) == 3", f"{v}.get('dtype') == {self.dtype!r}",
                f"type({sh} := {v}.get('shape')) is list", f"len({sh}) == {len(self.shape)}"]
        for i, want in enumerate(self.shape):
            cond.append(f"type({sh}[{i}]) is int")
            cond.append(f"{sh}[{i}] == {want!r}" if type(want) is int else f"{sh}[{i}] >= 0")
            dims.append(f"{sh}[{i}]")
        count = " * ".join(dims) or "1"
        dtype = _NUMPY_DTYPES[self.dtype]
        cond.append(f"{count} <= {MAX_ELEMENTS}")
        # decode's order: a name takes its length only once every dimension is a length within bounds
        cond += [f"dims.setdefault({want!r}, {sh}[{i}]) == {sh}[{i}]" for i, want in enumerate(self.shape)
                 if type(want) is str]
        cond += [f"type({v}_data := {v}.get('data')) is bytes",
                 f"len({v}_data) == {count} * {dtype.itemsize}",
                 f"({v}_array := frombuffer({v}_data, dtype=DTYPE_{dtype.str[1:]})) is not None"]
        if self.finite and dtype.kind == "f":
            cond.append(f"finite({v}_array)")
        return " and ".join(cond), f"{v}_array" if len(self.shape) == 1 else f"{v}_array.reshape({sh})"

    def schema(self) -> dict:
        dims = [{"const": d} if isinstance(d, int) else {} for d in self.shape]
        return {"type": "object", "additionalProperties": False, "required": ["dtype", "shape", "data"],
                "properties": {
                    "dtype": {"const": self.dtype},
                    "shape": {"type": "array", "items": {"type": "integer", "minimum": 0},
                              "prefixItems": dims, "minItems": len(dims), "maxItems": len(dims)},
                    "data": {"type": "string", "contentEncoding": "base64",
                             "description": "the elements, little-endian, C order"}}}

    def describe(self) -> str:
        shape = ", ".join("K" if d is None else str(d) for d in self.shape)
        comma = "," if len(self.shape) == 1 else ""
        unit = f", {self.unit}" if self.unit else ""
        return f"array `{self.dtype}` ({shape}{comma}){unit}"


# Up to this many elements an array's finiteness is checked in Python floats
# (cheaper than numpy's two calls on so few).
_FEW = 16


def _finite(flat: np.ndarray) -> bool:
    """Whether every element of a flat float array is finite. A finite sum means no
    NaN or infinity is in it; a sum that is not (an overflow, or one of them) is
    decided element by element."""
    if len(flat) <= _FEW:
        return all(map(math.isfinite, flat.tolist()))
    return math.isfinite(flat.sum()) or bool(np.isfinite(flat).all())


@dataclasses.dataclass(frozen=True)
class Nested(Kind):
    """A map declared as a Struct of its own; None travels as nil."""

    struct: type[Struct]

    def encode(self, value: Struct | None) -> dict[str, Any] | None:
        return None if value is None else value.to_map()

    def decode(self, value: Any, name: str, dims: dict[str, int]) -> Struct | None:
        return None if value is None else self.struct.from_map(value, name)

    def fast(self, v: str) -> tuple[str, str]:
        return f"{v} is None", "None"

    def schema(self) -> dict:
        return {"anyOf": [{"type": "null"}, self.struct.map_schema()]}

    def describe(self) -> str:
        return f"`{self.struct.__name__}` map or nil"


# ---- declarations ----

def wire(kind: Kind, doc: str, *, default: Any = dataclasses.MISSING, default_factory: Any = dataclasses.MISSING,
         absent: Any = dataclasses.MISSING) -> Any:
    """A declared field. ``absent``: the field may be missing on the wire (senders
    older than it); it then reads as absent(dims) if callable, else absent."""
    return dataclasses.field(default=default, default_factory=default_factory,
                             metadata={"kind": kind, "doc": doc, "absent": absent})


@functools.cache
def _declared(cls: type[Struct]) -> tuple[dataclasses.Field[Any], ...]:
    return tuple(f for f in dataclasses.fields(cls) if "kind" in f.metadata)


@functools.cache
def _plan(cls: type[Struct]) -> tuple[frozenset[str], tuple[tuple[str, Any, Any], ...], bool]:
    """What from_map walks: the names a map may hold, each field's (name, decode, absent),
    and whether an instance may be built by filling its __dict__ (every field is declared
    and set by __init__, which does nothing else)."""
    fields = _declared(cls)  # type: ignore[arg-type]  # mypy checks a class against Hashable with its instances' __hash__
    plain = (len(fields) == len(dataclasses.fields(cls)) and all(f.init for f in fields)
             and not hasattr(cls, "__post_init__") and not hasattr(cls, "__slots__"))
    return (frozenset(f.name for f in fields) | cls._envelope(),
            tuple((f.name, f.metadata["kind"].decode, f.metadata["absent"]) for f in fields), plain)


@functools.cache
def _encoders(cls: type[Struct]) -> tuple[tuple[str, Any], ...]:
    """What to_map walks: each declared field's (name, encode)."""
    return tuple((f.name, f.metadata["kind"].encode) for f in _declared(cls))  # type: ignore[arg-type]


# ---- the fast path: a decoder and an encoder per class, made from its declaration ----
#
# A robot decodes a sense and a leader message and encodes a command every tick, the world a
# command per robot; walking the declaration field by field (the plan above) is most of that
# cost (docs/benchmarks.md, "Runtime"). These functions are written out once per class from the
# same declaration, straight-line: each field's kind gives a condition under which its own
# decode would return a value without raising (Kind.fast), and where one does not hold, the
# field's decode runs, as the plan would run it, and raises what it would raise. A map the
# made decoder does not take whole (an unknown or a missing field) goes to the plan itself
# (tests/test_wire_fast.py holds both to the same results over hostile maps).

_MISSING = object()


def _namespace() -> dict[str, Any]:
    return {"isfinite": math.isfinite, "frombuffer": np.frombuffer, "finite": _finite, "MISSING": _MISSING,
            **{f"DTYPE_{d.str[1:]}": d for d in _NUMPY_DTYPES.values()}}


@functools.cache
def _fast_decoder(cls: type[Struct]) -> Any:
    """from_map's fast path for cls: the instance, or None when the map must go to the plan."""
    known, plan, plain = _plan(cls)  # type: ignore[arg-type]  # a class against Hashable, as in _plan
    ns: dict[str, Any] = {**_namespace(), "KNOWN": known, "cls": cls, "new": object.__new__}
    lines = ["def fast_from_map(obj):", "    if not KNOWN.issuperset(obj):", "        return None", "    dims = {}"]
    for i, (name, decode, absent) in enumerate(plan):
        kind = _declared(cls)[i].metadata["kind"]  # type: ignore[arg-type]  # as in _plan
        ns[f"decode_{i}"], ns[f"absent_{i}"], v = decode, absent, f"v{i}"
        lines.append(f"    {v} = obj.get({name!r}, MISSING)")
        fast = kind.fast(v)
        if fast is not None:
            lines += [f"    if {fast[0]}:", f"        f{i} = {fast[1]}", f"    elif {v} is MISSING:"]
        else:
            lines.append(f"    if {v} is MISSING:")
        if absent is dataclasses.MISSING:
            lines.append("        return None")
        else:
            lines.append(f"        f{i} = absent_{i}(dims)" if callable(absent) else f"        f{i} = absent_{i}")
        lines += ["    else:", f"        f{i} = decode_{i}({v}, {name!r}, dims)"]
    values = "{" + ", ".join(f"{name!r}: f{i}" for i, (name, _, _) in enumerate(plan)) + "}"
    if plain:
        lines += ["    struct = new(cls)", f"    struct.__dict__.update({values})"]
    else:
        lines.append(f"    struct = cls(**{values})")
    if cls.problem is not Struct.problem:
        lines += ["    problem = struct.problem()", "    if problem:", "        raise BadMessage('bad field', problem)"]
    lines.append("    return struct")
    ns["BadMessage"] = BadMessage
    exec("\n".join(lines), ns)   # noqa: S102 - source made above from the class's own declaration
    return ns["fast_from_map"]


@functools.cache
def _fast_encoder(cls: type[Struct], envelope: tuple[tuple[str, Any], ...] = ()) -> Any:
    """to_map for cls, written out: each field's value, or its kind's encode of it, in declared
    order, after the envelope's (name, value) pairs; with an envelope, packed (Message.pack)."""
    ns: dict[str, Any] = {"packb": msgpack.packb}
    items = [f"{name!r}: {value!r}" for name, value in envelope]
    for i, f in enumerate(_declared(cls)):  # type: ignore[arg-type]  # as in _plan
        kind = f.metadata["kind"]
        ns[f"encode_{i}"] = kind.encode
        value = f"values[{f.name!r}]"
        items.append(f"{f.name!r}: {value if kind.identity() else f'encode_{i}({value})'}")
    body = "{" + ", ".join(items) + "}"
    exec(f"def fast_encode(values):\n    return {f'packb({body})' if envelope else body}", ns)   # noqa: S102 - as above
    return ns["fast_encode"]


class Struct:
    """A declared map: fields, encoding, decoding and schema."""

    # What @dataclass gives every subclass; declared so that dataclasses.fields() takes a Struct class.
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def to_map(self) -> dict[str, Any]:
        return _fast_encoder(type(self))(self.__dict__)  # type: ignore[arg-type]  # Hashable as in _plan

    def to_map_by_plan(self) -> dict[str, Any]:
        """to_map walking the declaration: the twin of the encoder made from it."""
        encoders = _encoders(type(self))  # type: ignore[arg-type]  # mypy checks a class against Hashable with its instances' __hash__
        values = self.__dict__
        return {name: encode(values[name]) for name, encode in encoders}

    @classmethod
    def from_map(cls, obj: Any, where: str = "") -> Self:
        if type(obj) is dict:
            struct = _fast_decoder(cls)(obj)  # type: ignore[arg-type]  # Hashable as in _plan
            if struct is not None:
                return struct
        return cls.from_map_by_plan(obj, where)

    @classmethod
    def from_map_by_plan(cls, obj: Any, where: str = "") -> Self:
        """from_map walking the declaration field by field: the reference the decoder made
        from it is held to, and what decides every map that decoder does not take whole."""
        if not isinstance(obj, dict):
            raise BadMessage("bad field", f"{where or cls.__name__} is not a map")
        known, plan, plain = _plan(cls)  # type: ignore[arg-type]  # mypy checks a class against Hashable with its instances' __hash__
        if not known.issuperset(obj):
            unknown = set(obj) - known
            raise BadMessage("bad field", f"unknown field {sorted(map(str, unknown))[0]!r}")
        dims: dict[str, int] = {}
        values: dict[str, Any] = {}
        for name, decode, absent in plan:
            if name in obj:
                values[name] = decode(obj[name], name, dims)
            elif absent is not dataclasses.MISSING:
                values[name] = absent(dims) if callable(absent) else absent
            else:
                raise BadMessage("missing field", name)
        if plain:
            # what the dataclass's __init__ would do, without its call and a setattr per field
            struct = cls.__new__(cls)
            struct.__dict__.update(values)
        else:
            struct = cls(**values)
        problem = struct.problem()
        if problem:
            raise BadMessage("bad field", problem)
        return struct

    def problem(self) -> str | None:
        """What is wrong across fields (e.g. a scan's geometry), or None."""
        return None

    @classmethod
    def _envelope(cls) -> set[str]:
        return set()

    @classmethod
    def map_schema(cls) -> dict[str, Any]:
        fields = _declared(cls)  # type: ignore[arg-type]  # mypy checks a class against Hashable with its instances' __hash__
        properties = {f.name: {**f.metadata["kind"].schema(), "description": f.metadata["doc"]} for f in fields}
        required = [f.name for f in fields if f.metadata["absent"] is dataclasses.MISSING]
        return {"type": "object", "description": (cls.__doc__ or "").strip().split("\n\n")[0],
                "properties": properties, "required": required, "additionalProperties": False}


class Message(Struct):
    """A Struct sent on its own: the map also carries ``v`` (schema version) and ``type``."""

    TYPE: ClassVar[str]
    TITLE: ClassVar[str]
    VERSION: ClassVar[int] = 1
    # The largest payload of this type a receiver decodes (bytes); larger ones
    # are dropped before decoding, as "too large".
    MAX_BYTES: ClassVar[int] = 64 * 1024

    def pack(self) -> bytes:
        cls = type(self)
        return _fast_encoder(cls, (("v", cls.VERSION), ("type", cls.TYPE)))(self.__dict__)  # type: ignore[arg-type]  # Hashable as in _plan

    def pack_by_plan(self) -> bytes:
        """pack walking the declaration: the twin of the packer made from it."""
        return msgpack.packb({"v": self.VERSION, "type": self.TYPE, **self.to_map_by_plan()})

    @classmethod
    def unpack(cls, payload: bytes) -> Self:
        if len(payload) > cls.MAX_BYTES:
            raise BadMessage("too large", f"{len(payload)} bytes")
        try:
            # explicit limits: no container or string can ask for more than the payload could hold
            obj = msgpack.unpackb(payload, raw=False, strict_map_key=True, max_bin_len=cls.MAX_BYTES,
                                  max_str_len=MAX_TEXT, max_array_len=MAX_ITEMS, max_map_len=MAX_ITEMS,
                                  max_ext_len=0)
        except Exception as e:  # msgpack raises several unrelated exception types
            raise BadMessage("not msgpack", type(e).__name__) from None
        if not isinstance(obj, dict):
            raise BadMessage("not a map")
        if obj.get("v") != cls.VERSION:
            raise BadMessage("wrong version", repr(obj.get("v")))
        if obj.get("type") != cls.TYPE:
            raise BadMessage("wrong type", repr(obj.get("type")))
        return cls.from_map(obj)

    @classmethod
    def _envelope(cls) -> set[str]:
        return {"v", "type"}

    @classmethod
    def json_schema(cls) -> dict:
        body = cls.map_schema()
        envelope = {"v": {"const": cls.VERSION, "description": "schema version"},
                    "type": {"const": cls.TYPE, "description": "message type"}}
        return {"$schema": SCHEMA_DIALECT, "title": cls.TITLE,
                "description": f"{body['description']} (the JSON view of a msgpack map)",
                "type": "object", "properties": {**envelope, **body["properties"]},
                "required": ["v", "type", *body["required"]], "additionalProperties": False}


def json_view(value: Any) -> Any:
    """A decoded msgpack value as JSON has it: bytes become base64 strings."""
    if isinstance(value, bytes):
        return base64.b64encode(value).decode("ascii")
    if isinstance(value, dict):
        return {k: json_view(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_view(v) for v in value]
    return value
