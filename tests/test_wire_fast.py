"""The decoder and encoder swarm/wire.py writes out for each class from its declaration
(the fast path) against walking the declaration field by field (the plan, the reference):
the same instance or the same refusal for every map, hostile ones included; the same map,
in the same order, from every instance."""

from __future__ import annotations

import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.messages import (
    MESSAGES,
    BadMessage,
    Command,
    Event,
    Hello,
    Leader,
    Run,
    RunScenario,
    Scan,
    Sense,
    WorldState,
)
from swarm.wire import MAX_ELEMENTS, Message, Struct

SCAN = Scan(start=-1.5, increment=0.01, range_min=0.05, range_max=4.0, ranges=np.linspace(0.1, 4.0, 16, dtype="<f4"))
EXAMPLES: list[Struct] = [
    Sense(robot=3, tick=7, time=0.7, dt=0.1, pose=np.array([1.0, 2.0, 0.5]), velocity=np.array([0.1, -0.2]),
          points=np.array([[1.5, 2.0], [0.3, 0.4]])),
    Sense(robot=0, tick=0, time=0.0, dt=0.05, pose=np.zeros(3), velocity=np.zeros(2), points=np.zeros((0, 2)),
          scan=SCAN),
    SCAN,
    Command(robot=2, tick=9, velocity=np.array([math.pi, -1e-300]), model="unicycle"),
    Leader(tick=1, time=0.1, q=np.array([0.01, 0.0]), p=np.array([0.1, 0.0])),
    WorldState(tick=4, time=0.4, q=np.zeros((5, 2)), p=np.ones((5, 2)), alive=np.ones(5, np.uint8), min_distance=0.5,
               drops={"not msgpack": 2}, late=np.arange(5, dtype="<u4"), losses=np.zeros(5, dtype="<u4")),
    Event(kind="lost", tick=3, robot=1, detail={"x": [1, {"y": 2}]}),
    Run(run=5, phase="running", mode="lockstep", tick=0, dt=0.1, timeout=2.0, robots=4, digest="ab", host="h",
        pid=9, version="1"),
    Hello(robot=1, run=5, mode="realtime", digest="ab", host="h", pid=9, version="1", role="leader"),
    RunScenario(run=5, digest="ab", toml=np.frombuffer(b"[world]\ndt = 0.1\n", dtype=np.uint8)),
]


def test_every_message_type_has_an_example():
    assert set(MESSAGES.values()) <= {type(e) for e in EXAMPLES}


def _outcome(decode: Any, obj: Any) -> tuple[str, Any]:
    try:
        return "ok", decode(obj)
    except BadMessage as e:
        return "refused", (e.reason, str(e))


def _same(a: Any, b: Any) -> bool:
    """Equal values, arrays equal in dtype, shape and every byte (so NaN and -0.0 count)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
                and a.flags.writeable == b.flags.writeable)
    if isinstance(a, Struct) or isinstance(b, Struct):
        return type(a) is type(b) and a.__dict__.keys() == b.__dict__.keys() and all(
            _same(a.__dict__[k], b.__dict__[k]) for k in a.__dict__)
    return type(a) is type(b) and a == b


def _assert_decoders_agree(cls: type[Struct], obj: Any) -> None:
    fast, plan = _outcome(cls.from_map, obj), _outcome(cls.from_map_by_plan, obj)
    assert fast[0] == plan[0], (obj, fast, plan)
    assert _same(fast[1], plan[1]) if fast[0] == "ok" else fast[1] == plan[1], (obj, fast, plan)


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: type(e).__name__)
def test_the_encoder_writes_the_plans_map_and_the_decoder_reads_it_back(example):
    made, planned = example.to_map(), example.to_map_by_plan()
    assert list(made) == list(planned) and msgpack.packb(made) == msgpack.packb(planned)
    if isinstance(example, Message):
        assert example.pack() == example.pack_by_plan()
    _assert_decoders_agree(type(example), msgpack.unpackb(msgpack.packb(made)))


# What a hostile sender puts in a field: anything msgpack carries, and near misses of a well-formed array.
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True),
                    st.text(max_size=6), st.binary(max_size=40),
                    st.sampled_from([-2, -1, 0, 1, 0.0, -0.0, 1.0, "point", "lost", "robot"]))   # the kinds' edges
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=4)),
                      max_leaves=12)
dims = st.one_of(st.integers(-2, 6), st.sampled_from([True, False, 2.0, 3.0, None, "3", MAX_ELEMENTS, 2**64, -2**63]))
dtypes = st.sampled_from(["<f8", "<f4", "|u1", "<i8", "<u4", ">f8", "f8", "", None, 1])


@st.composite
def arrays(draw: st.DrawFn) -> dict:
    """A map shaped like an array, each part maybe wrong: dtype, shape, data length and values."""
    shape = draw(st.lists(dims, max_size=3))
    dtype = draw(dtypes)
    count = math.prod(d for d in shape if type(d) is int and 0 <= d <= 64)
    itemsize = {"<f8": 8, "<f4": 4, "|u1": 1, "<i8": 8, "<u4": 4}.get(str(dtype), 8)
    special = draw(st.lists(st.sampled_from([0.0, -0.0, 1.5, math.nan, math.inf, -math.inf, 1e308]),
                            min_size=1, max_size=4))
    data = np.resize(np.array(special), count).astype("<f8").tobytes()[:count * itemsize] if itemsize == 8 \
        else draw(st.binary(min_size=count * itemsize, max_size=count * itemsize))
    data = data[:len(data) + draw(st.integers(-2, 0))] + b"\0" * draw(st.integers(0, 1))
    array: dict[str, Any] = {"dtype": dtype, "shape": shape, "data": data}
    for key in draw(st.lists(st.sampled_from(["dtype", "shape", "data"]), max_size=1)):
        del array[key]
    if draw(st.booleans()):
        array[draw(st.sampled_from(["extra", "dtype"]))] = draw(scalars)
    return array


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(EXAMPLES), st.data())
def test_a_map_with_fields_replaced_or_dropped_gets_the_plans_answer(example, data):
    obj = msgpack.unpackb(msgpack.packb(example.to_map_by_plan()))
    for _ in range(data.draw(st.integers(1, 3))):
        key = data.draw(st.sampled_from([*sorted(obj), "unknown"]))
        action = data.draw(st.sampled_from(["value", "array", "drop"]))
        if action == "drop":
            obj.pop(key, None)
        else:
            obj[key] = data.draw(values if action == "value" else arrays())
    _assert_decoders_agree(type(example), obj)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(EXAMPLES), values)
def test_anything_in_place_of_the_map_gets_the_plans_answer(example, value):
    _assert_decoders_agree(type(example), value)


def test_near_misses_of_a_well_formed_array_go_to_the_plan():
    """Each breaks one rule the plan checks; the fast path must not take any of them."""
    good = msgpack.unpackb(msgpack.packb(EXAMPLES[0].to_map_by_plan()))
    points = good["points"]
    for bad in ({**points, "shape": [2.0, 2]}, {**points, "shape": [True, 2]}, {**points, "shape": [2, 2, 1]},
                {**points, "shape": [-1, 2]}, {**points, "dtype": "<f4"}, {**points, "data": points["data"][:-1]},
                {**points, "data": bytearray(points["data"])}, {**points, "extra": 1},
                {**points, "data": np.array([[np.nan, 0], [0, 0]]).tobytes()}):
        refused = _outcome(Sense.from_map, {**good, "points": bad})
        assert refused[0] == "refused" and refused == _outcome(Sense.from_map_by_plan, {**good, "points": bad})


# Each kind's edges: the bounds of Int and Real, bools that are ints to Python, text near the choices.
EDGES = [-2, -1, 0, 1, 2**63 - 1, 2**64 - 1, -2**63, -0.0, 0.0, 5e-324, 1.0, math.nan, math.inf, -math.inf, True,
         False, None, "", "point", "unicycle", "lost", "robot", "leader", "running", "lockstep", "x" * 65, "\x07",
         b"", b"\0" * 8, [], [1], {}, {"a": 1}, {"a": -1}, {"a": True}]


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: type(e).__name__)
def test_every_field_at_each_kinds_edges_gets_the_plans_answer(example):
    base = msgpack.unpackb(msgpack.packb(example.to_map_by_plan()))
    for key in base:
        for edge in EDGES:
            _assert_decoders_agree(type(example), {**base, key: edge})


def test_arrays_that_disagree_on_a_named_length_go_to_the_plan():
    """WorldState's arrays share N: a well-formed array of another length anywhere is refused,
    as the plan refuses it; the same array at the right length is taken."""
    state = next(e for e in EXAMPLES if isinstance(e, WorldState))
    base = msgpack.unpackb(msgpack.packb(state.to_map_by_plan()))
    for key in ("q", "p", "alive", "late", "losses"):
        for n in (4, 5, 6):
            array = np.zeros((n, 2) if key in ("q", "p") else n, dtype=state.__dict__[key].dtype)
            obj = {**base, key: {"dtype": array.dtype.str, "shape": list(array.shape), "data": array.tobytes()}}
            fast = _outcome(WorldState.from_map, obj)
            assert fast[0] == ("ok" if n == 5 else "refused"), (key, n, fast)
            _assert_decoders_agree(WorldState, obj)
