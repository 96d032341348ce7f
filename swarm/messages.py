"""Wire messages (design.md section 4): versioned msgpack maps.

Each message is a small frozen dataclass with ``pack() -> bytes`` and
``unpack(bytes)``. Numeric arrays travel as raw little-endian bytes with
their dtype and shape. ``unpack`` validates everything a receiver relies on
(version, fields, types, sizes, finiteness) and raises ``BadMessage`` with a
short reason that receivers use as the drop counter's name.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import msgpack
import numpy as np

VERSION = 1
# Bigger arrays than this are refused before they are allocated: a scan of
# 100k beams or 10k robots is far beyond any scenario we run.
MAX_ELEMENTS = 1 << 20
_DTYPES = {"<f8": np.float64, "<f4": np.float32, "|u1": np.uint8, "<i8": np.int64, "<u4": np.uint32}


class BadMessage(ValueError):
    """A message a receiver must drop; ``reason`` names the drop counter."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


def now_ns() -> int:
    return time.time_ns()


def encode_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a)
    dtype = a.dtype.newbyteorder("<") if a.dtype.byteorder not in "|<" else a.dtype
    return {"dtype": dtype.str, "shape": list(a.shape), "data": a.astype(dtype, copy=False).tobytes()}


def decode_array(value: Any, name: str, shape: tuple[int | None, ...], dtype: str = "<f8",
                 finite: bool = True) -> np.ndarray:
    """Decode an array field; None in ``shape`` is any length."""
    if value is None:
        raise BadMessage("missing field", name)
    if not isinstance(value, dict) or set(value) != {"dtype", "shape", "data"}:
        raise BadMessage("bad field", f"{name} is not an array")
    if value["dtype"] != dtype:
        raise BadMessage("bad field", f"{name} dtype {value['dtype']!r}, expected {dtype}")
    dims = value["shape"]
    if (not isinstance(dims, list) or len(dims) != len(shape)
            or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in dims)
            or any(want is not None and d != want for d, want in zip(dims, shape))):
        raise BadMessage("bad field", f"{name} shape {dims!r}, expected {shape}")
    count = int(np.prod(dims)) if dims else 1
    if count > MAX_ELEMENTS:
        raise BadMessage("too large", f"{name} has {count} elements")
    data = value["data"]
    if not isinstance(data, bytes) or len(data) != count * np.dtype(_DTYPES[dtype]).itemsize:
        raise BadMessage("bad field", f"{name} size does not match its shape")
    a = np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(dims)
    if finite and a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise BadMessage("not finite", name)
    return a


def _check(obj: dict, name: str, kind: type | tuple[type, ...], finite: bool = True) -> Any:
    if name not in obj:
        raise BadMessage("missing field", name)
    value = obj[name]
    if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
        raise BadMessage("bad field", f"{name} is a bool")
    if kind is float and isinstance(value, int):
        value = float(value)
    if not isinstance(value, kind):
        raise BadMessage("bad field", f"{name} has type {type(value).__name__}")
    if finite and isinstance(value, float) and not np.isfinite(value):
        raise BadMessage("not finite", name)
    return value


def _load(payload: bytes, type_name: str) -> dict:
    try:
        obj = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as e:  # msgpack raises several unrelated exception types
        raise BadMessage("not msgpack", type(e).__name__) from None
    if not isinstance(obj, dict):
        raise BadMessage("not a map")
    if obj.get("v") != VERSION:
        raise BadMessage("wrong version", repr(obj.get("v")))
    if obj.get("type") != type_name:
        raise BadMessage("wrong type", repr(obj.get("type")))
    return obj


def _nonnegative(value: int, name: str) -> int:
    if value < 0:
        raise BadMessage("bad field", f"{name} is negative")
    return value


@dataclass(frozen=True)
class Scan:
    """A laser scan in the robot frame: beam k points at heading + start + k * increment
    (rad); ranges (B,) float32 m, range_max where a beam hit nothing."""

    start: float
    increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray

    @property
    def full_circle(self) -> bool:
        return abs(len(self.ranges) * self.increment - 2.0 * np.pi) < 1e-9

    def to_map(self) -> dict:
        return {"start": self.start, "increment": self.increment, "range_min": self.range_min,
                "range_max": self.range_max, "ranges": encode_array(self.ranges)}

    @classmethod
    def from_map(cls, o: Any) -> "Scan":
        if not isinstance(o, dict):
            raise BadMessage("bad field", "scan is not a map")
        scan = cls(start=_check(o, "start", float), increment=_check(o, "increment", float),
                   range_min=_check(o, "range_min", float), range_max=_check(o, "range_max", float),
                   ranges=decode_array(o.get("ranges"), "ranges", (None,), dtype="<f4"))
        if not (scan.increment > 0 and 0 <= scan.range_min < scan.range_max):
            raise BadMessage("bad field", "scan geometry")
        return scan


@dataclass(frozen=True)
class Sense:
    """World -> robot: one tick's odometry and what the robot senses.

    pose (3,): x, y (m) and heading (rad), world frame; velocity (2,) m/s;
    points (K, 2): closest points of detected objects, world frame (ideal
    sensing), in the world's detection order; empty with lidar sensing,
    which sends ``scan`` instead.
    """

    TYPE: ClassVar[str] = "sense"
    robot: int
    tick: int
    time: float
    dt: float
    pose: np.ndarray
    velocity: np.ndarray
    points: np.ndarray
    stamp_ns: int = field(default_factory=now_ns)
    scan: Scan | None = None

    def pack(self) -> bytes:
        return msgpack.packb({"v": VERSION, "type": self.TYPE, "stamp_ns": self.stamp_ns,
                              "robot": self.robot, "tick": self.tick, "time": self.time,
                              "dt": self.dt, "pose": encode_array(self.pose),
                              "velocity": encode_array(self.velocity),
                              "points": encode_array(self.points),
                              "scan": self.scan.to_map() if self.scan is not None else None})

    @classmethod
    def unpack(cls, payload: bytes) -> "Sense":
        o = _load(payload, cls.TYPE)
        dt = _check(o, "dt", float)
        if not dt > 0:
            raise BadMessage("bad field", "dt must be positive")
        return cls(robot=_nonnegative(_check(o, "robot", int), "robot"),
                   tick=_nonnegative(_check(o, "tick", int), "tick"),
                   time=_check(o, "time", float), dt=dt,
                   pose=decode_array(o.get("pose"), "pose", (3,)),
                   velocity=decode_array(o.get("velocity"), "velocity", (2,)),
                   points=decode_array(o.get("points"), "points", (None, 2)),
                   stamp_ns=_check(o, "stamp_ns", int),
                   scan=Scan.from_map(o["scan"]) if o.get("scan") is not None else None)


@dataclass(frozen=True)
class Command:
    """Robot -> world: the command for the tick it echoes.

    model "point": velocity is p_i (m/s, world frame); model "unicycle":
    velocity is the wheel command (v m/s, omega rad/s) of eq. (32).
    """

    TYPE: ClassVar[str] = "cmd"
    robot: int
    tick: int
    velocity: np.ndarray
    stamp_ns: int = field(default_factory=now_ns)
    # stamp_ns of the sense message this command answers (latency measurement)
    sense_stamp_ns: int = 0
    model: str = "point"

    def pack(self) -> bytes:
        return msgpack.packb({"v": VERSION, "type": self.TYPE, "stamp_ns": self.stamp_ns,
                              "robot": self.robot, "tick": self.tick,
                              "velocity": encode_array(self.velocity),
                              "sense_stamp_ns": self.sense_stamp_ns, "model": self.model})

    @classmethod
    def unpack(cls, payload: bytes) -> "Command":
        o = _load(payload, cls.TYPE)
        return cls(robot=_nonnegative(_check(o, "robot", int), "robot"),
                   tick=_nonnegative(_check(o, "tick", int), "tick"),
                   velocity=decode_array(o.get("velocity"), "velocity", (2,)),
                   stamp_ns=_check(o, "stamp_ns", int),
                   sense_stamp_ns=_check(o, "sense_stamp_ns", int),
                   model=_model(o))


def _model(o: dict) -> str:
    # absent in recordings made before the unicycle existed: those are point robots
    model = _check(o, "model", str) if "model" in o else "point"
    if model not in ("point", "unicycle"):
        raise BadMessage("bad field", f"unknown model {model!r}")
    return model


@dataclass(frozen=True)
class Leader:
    """Leader -> all: the gamma agent at a tick: q (2,) m, p (2,) m/s, world frame."""

    TYPE: ClassVar[str] = "leader"
    tick: int
    time: float
    q: np.ndarray
    p: np.ndarray
    stamp_ns: int = field(default_factory=now_ns)

    def pack(self) -> bytes:
        return msgpack.packb({"v": VERSION, "type": self.TYPE, "stamp_ns": self.stamp_ns,
                              "tick": self.tick, "time": self.time,
                              "q": encode_array(self.q), "p": encode_array(self.p)})

    @classmethod
    def unpack(cls, payload: bytes) -> "Leader":
        o = _load(payload, cls.TYPE)
        return cls(tick=_nonnegative(_check(o, "tick", int), "tick"), time=_check(o, "time", float),
                   q=decode_array(o.get("q"), "q", (2,)), p=decode_array(o.get("p"), "p", (2,)),
                   stamp_ns=_check(o, "stamp_ns", int))


@dataclass(frozen=True)
class WorldState:
    """World -> observers: the truth at a tick.

    q, p (N, 2) m and m/s; alive (N,) 1 for robots whose process is present;
    min_distance: the run's metric so far (m, or -1 before the first state);
    drops: messages the world dropped so far, by reason;
    late (N,): robot-ticks so far in which the robot was alive and its command
    did not arrive in time; losses (N,): how often the world has lost the
    robot's liveliness token so far. A fault report counts with these, since
    an observer cut off with the robots misses events; recordings made
    before they existed read as zeros.
    """

    TYPE: ClassVar[str] = "state"
    tick: int
    time: float
    q: np.ndarray
    p: np.ndarray
    alive: np.ndarray
    min_distance: float = -1.0
    drops: dict = field(default_factory=dict)
    stamp_ns: int = field(default_factory=now_ns)
    late: np.ndarray | None = None
    losses: np.ndarray | None = None

    def pack(self) -> bytes:
        zeros = np.zeros(len(self.q), np.uint32)
        late = zeros if self.late is None else self.late.astype(np.uint32)
        losses = zeros if self.losses is None else self.losses.astype(np.uint32)
        return msgpack.packb({"v": VERSION, "type": self.TYPE, "stamp_ns": self.stamp_ns,
                              "tick": self.tick, "time": self.time, "q": encode_array(self.q),
                              "p": encode_array(self.p), "alive": encode_array(self.alive),
                              "min_distance": self.min_distance, "drops": self.drops,
                              "late": encode_array(late), "losses": encode_array(losses)})

    @classmethod
    def unpack(cls, payload: bytes) -> "WorldState":
        o = _load(payload, cls.TYPE)
        q = decode_array(o.get("q"), "q", (None, 2))
        drops = _check(o, "drops", dict)
        if not all(isinstance(k, str) and isinstance(v, int) for k, v in drops.items()):
            raise BadMessage("bad field", "drops")
        return cls(tick=_nonnegative(_check(o, "tick", int), "tick"), time=_check(o, "time", float),
                   q=q, p=decode_array(o.get("p"), "p", (len(q), 2)),
                   alive=decode_array(o.get("alive"), "alive", (len(q),), dtype="|u1"),
                   min_distance=_check(o, "min_distance", float), drops=drops,
                   stamp_ns=_check(o, "stamp_ns", int),
                   late=_counts(o, "late", len(q)), losses=_counts(o, "losses", len(q)))


def _counts(o: dict, name: str, n: int) -> np.ndarray:
    """An optional per-robot counter array (zeros if the sender predates it)."""
    return decode_array(o[name], name, (n,), dtype="<u4") if name in o else np.zeros(n, np.uint32)


EVENT_KINDS = ("joined", "lost", "late", "stopped", "collision", "started", "finished")


@dataclass(frozen=True)
class Event:
    """World -> observers: something happened at a tick. ``robot`` is -1 if
    none; ``detail`` is a small msgpack-able map (for "finished", the metrics)."""

    TYPE: ClassVar[str] = "event"
    kind: str
    tick: int
    robot: int = -1
    detail: dict = field(default_factory=dict)
    stamp_ns: int = field(default_factory=now_ns)

    def pack(self) -> bytes:
        return msgpack.packb({"v": VERSION, "type": self.TYPE, "stamp_ns": self.stamp_ns,
                              "kind": self.kind, "tick": self.tick, "robot": self.robot,
                              "detail": self.detail})

    @classmethod
    def unpack(cls, payload: bytes) -> "Event":
        o = _load(payload, cls.TYPE)
        kind = _check(o, "kind", str)
        if kind not in EVENT_KINDS:
            raise BadMessage("bad field", f"unknown event kind {kind!r}")
        robot = _check(o, "robot", int)
        if robot < -1:
            raise BadMessage("bad field", f"robot {robot}")
        return cls(kind=kind, tick=_nonnegative(_check(o, "tick", int), "tick"), robot=robot,
                   detail=_check(o, "detail", dict, finite=False), stamp_ns=_check(o, "stamp_ns", int))
