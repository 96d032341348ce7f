"""Fuzzing every decoder a subscriber uses: bad input is refused with a named reason, never
crashes, and whatever is accepted is a message that packs back to itself."""

import msgpack
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.messages import BadMessage, Command, Event, Leader, Sense, WorldState
from swarm.wire import Message

KINDS = (Sense, Command, Leader, WorldState, Event)
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=True),
                    st.text(max_size=8), st.binary(max_size=64))
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=8), inner, max_size=6)),
                      max_leaves=20)


# every drop counter a decoder may name (swarm/wire.py)
REASONS = {"bad field", "missing field", "not a map", "not finite", "not msgpack", "too large", "wrong type",
           "wrong version"}


def _refused(kind: type[Message], payload: bytes) -> str:
    """The reason `kind` refuses the payload with; fails if it was accepted."""
    try:
        message = kind.unpack(payload)
    except BadMessage as e:
        assert e.reason in REASONS, e.reason
        return e.reason
    raise AssertionError(f"{kind.__name__} accepted {payload[:80]!r}: {message}")


def _refused_or_valid(kind: type[Message], payload: bytes) -> None:
    """Either refused with a named reason, or a valid `kind` that packs and unpacks back to
    the same bytes (nothing accepted is half-decoded)."""
    try:
        message = kind.unpack(payload)
    except BadMessage as e:
        assert e.reason in REASONS, e.reason
        return
    assert type(message) is kind
    again = kind.unpack(message.pack())
    assert again.pack() == message.pack()


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes(payload):
    for kind in KINDS:
        _refused(kind, payload)


@settings(max_examples=300, deadline=None)
@given(values)
def test_random_msgpack_values(value):
    payload = msgpack.packb(value, use_bin_type=True)
    for kind in KINDS:     # no envelope ("v", "type") can come out of these values
        _refused(kind, payload)


def _valid():
    return [Sense(robot=1, tick=2, time=0.2, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.ones((3, 2))),
            Command(robot=1, tick=2, velocity=np.zeros(2)),
            Leader(tick=2, time=0.2, q=np.zeros(2), p=np.zeros(2)),
            WorldState(tick=2, time=0.2, q=np.zeros((2, 2)), p=np.zeros((2, 2)), alive=np.ones(2, np.uint8)),
            Event(kind="lost", tick=2, robot=1)]


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 4), st.data())
def test_valid_messages_with_one_field_replaced(which, data):
    message = _valid()[which]
    raw = msgpack.unpackb(message.pack())
    key = data.draw(st.sampled_from(sorted(raw)))
    raw[key] = data.draw(values)
    _refused_or_valid(type(message), msgpack.packb(raw, use_bin_type=True))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 4), st.integers(0, 400))
def test_truncated_messages(which, cut):
    payload = _valid()[which].pack()
    assert _refused(type(_valid()[which]), payload[:min(cut, len(payload) - 1)]) == "not msgpack"


def test_huge_arrays_are_refused_before_allocation():
    raw = msgpack.unpackb(_valid()[0].pack())
    raw["points"] = {"dtype": "<f8", "shape": [10**9, 2], "data": b""}
    try:
        Sense.unpack(msgpack.packb(raw))
    except BadMessage as e:
        assert e.reason == "too large"
    else:
        raise AssertionError("accepted a 2e9-element array")
