"""Golden recordings (docs/contract.md, "Changing a message"): files written by
earlier code are checked in with their analysis, and must keep reading to it,
also once a message has gained a field declared with ``absent=``.

* ``golden.mcap``: 4 particles, ideal sensing, written before the unicycle,
  laser scans and the per-robot counts (its messages lack ``scan``,
  ``model``, ``late`` and ``losses``).
* ``golden_unicycle.mcap``: 3 unicycles with laser scans, written with
  every field of its day (``swarm sim tests/data/golden_unicycle.toml
  --record ...``), wheel commands clipped at its low omega_max.
"""

import dataclasses
import json
from collections.abc import Callable
from typing import TypeVar

import msgpack
import numpy as np
import pytest
from conftest import ROOT

from swarm.keys import message_type
from swarm.messages import MESSAGES, Command, Scan, Sense, WorldState
from swarm.tools.record.analyze import analyze
from swarm.tools.record.mcap_file import read_recording
from swarm.wire import Array, BadMessage, Int, Message, Nested, Real, wire

DATA = ROOT / "tests" / "data"
GOLDEN = ("golden", "golden_unicycle")
T = TypeVar("T")
# Fields each file's messages were written without, by message type: what `absent=` must fill in.
WRITTEN_WITHOUT = {
    "golden": {"sense": {"scan", "leader"}, "cmd": {"model"}, "state": {"late", "losses"}},
    "golden_unicycle": {"sense": {"leader"}},
}


def _recorded(name: str) -> list[tuple[str, bytes]]:
    """(message type, payload) of every message of a golden file, in file order."""
    recording = read_recording(DATA / f"{name}.mcap")
    assert recording.complete and not recording.error
    out = []
    for m in recording.messages:
        kind = message_type(m.topic)
        assert kind is not None, m.topic
        out.append((kind, m.data))
    return out


def _fields(message) -> dict:
    return {f.name: getattr(message, f.name) for f in dataclasses.fields(message)}


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype \
            and np.array_equal(a, b)
    if dataclasses.is_dataclass(a) and dataclasses.is_dataclass(b):
        # not strict: a later declaration's added fields come last, and only the shared ones compare
        return all(_same(x, y) for x, y in zip(_fields(a).values(), _fields(b).values(), strict=False))
    return a == b


def _extended(cls: type[T], *fields: tuple) -> type[T]:
    """The declaration of cls with fields added, as a later version of the code would
    declare them (kw_only, so where a field goes changes no construction)."""
    later = dataclasses.make_dataclass(cls.__name__, fields, bases=(cls,), frozen=True, kw_only=True)
    assert issubclass(later, cls)   # make_dataclass is typed as returning a bare `type`
    return later


# A field every type gains, read as 0 from a message written without it.
HOPS = ("hops", int, wire(Int(), "routers the message passed", default=0, absent=0))
# A per-robot field the state gains, read as zeros of the message's own N (absent(dims)).
CHARGE = ("charge", np.ndarray, wire(Array("<f8", ("N",)), "battery charge of each robot, 0-1",
                                     default=None, absent=lambda dims: np.zeros(dims["N"])))
# A nested struct's new field: the scan's gain, 1 in scans written before it.
GAIN = ("gain", float, wire(Real(), "receiver gain", default=1.0, absent=1.0))


def _later_declarations() -> dict[str, type[Message]]:
    scan = _extended(Scan, GAIN)
    later = {kind: _extended(cls, HOPS) for kind, cls in MESSAGES.items()}
    later["state"] = _extended(WorldState, HOPS, CHARGE)
    later["sense"] = _extended(Sense, HOPS, ("scan", scan, wire(Nested(scan), "the laser scan, or nil",
                                                                default=None, absent=None)))
    return later


@pytest.mark.parametrize("name", GOLDEN)
def test_a_golden_recording_still_analyses_to_its_summary(name):
    report = analyze(DATA / f"{name}.mcap")
    expected = json.loads((DATA / f"{name}_summary.json").read_text())
    for key in ("complete", "messages", "metrics", "channels", "missing_ticks", "max_gap_ms"):
        assert report[key] == expected[key], key
    assert report["undecodable"] == {}, "a golden message no longer decodes"
    # H involves log and cos, whose last bit may differ between numpy builds
    for key, value in expected["hamiltonian"].items():
        assert report["hamiltonian"][key] == pytest.approx(value, rel=1e-9, abs=1e-12), key


def test_the_unicycle_golden_file_exercises_what_it_is_for():
    report = analyze(DATA / "golden_unicycle.mcap")
    assert report["metrics"]["saturation"]["omega"] > 0
    kinds = {kind for kind, _ in _recorded("golden_unicycle")}
    assert kinds == {"sense", "cmd", "leader", "state", "event"}


@pytest.mark.parametrize("name", GOLDEN)
def test_a_golden_file_lacks_only_fields_declared_with_absent(name):
    for kind, payload in _recorded(name):
        cls = MESSAGES[kind]
        declared = {f.name: f for f in dataclasses.fields(cls) if "kind" in f.metadata}
        missing = set(declared) - set(msgpack.unpackb(payload))
        assert missing == WRITTEN_WITHOUT[name].get(kind, set()), kind
        assert all(declared[f].metadata["absent"] is not dataclasses.MISSING for f in missing), kind
        message = cls.unpack(payload)
        for field in missing:
            absent = declared[field].metadata["absent"]
            if not callable(absent):
                assert getattr(message, field) == absent, field
        if kind == "cmd":
            assert isinstance(message, Command)
            assert message.model == ("unicycle" if name == "golden_unicycle" else "point")


@pytest.mark.parametrize("name", GOLDEN)
def test_a_golden_file_decodes_after_a_field_with_absent_is_added(name):
    later = _later_declarations()
    for kind, payload in _recorded(name):
        today, extended = MESSAGES[kind].unpack(payload), later[kind].unpack(payload)
        assert type(extended) is later[kind]
        added = _fields(extended)   # the later fields, which the declarations mypy sees lack
        assert added["hops"] == 0
        for field, value in _fields(today).items():
            if field == "scan" and value is not None:
                assert added["scan"].gain == 1.0 and _same(added["scan"], value)
            else:
                assert _same(added[field], value), (kind, field)
        if kind == "state":
            assert isinstance(today, WorldState)
            assert added["charge"].shape == (len(today.q),) and not added["charge"].any()


def test_a_message_with_the_new_field_reads_back_and_an_old_receiver_refuses_it():
    """The cost of adding a field: a receiver still on the old declaration refuses a
    message that has it (unknown field), so a run's processes must be of one version."""
    later = _later_declarations()
    payload = next(p for kind, p in _recorded("golden_unicycle") if kind == "cmd")
    old = Command.unpack(payload)
    # the later Command's fields are made at run time: its constructor is one mypy cannot see
    declare: Callable[..., Message] = later["cmd"]
    newer = declare(**_fields(old), hops=2)
    assert _fields(later["cmd"].unpack(newer.pack()))["hops"] == 2
    with pytest.raises(BadMessage, match="unknown field 'hops'") as refused:
        Command.unpack(newer.pack())
    assert refused.value.reason == "bad field"


@pytest.mark.parametrize("name", GOLDEN)
def test_a_version_bump_leaves_no_golden_message_readable(name):
    """What a VERSION bump costs (docs/contract.md): every recording made before it."""
    for kind, payload in _recorded(name):
        bumped = dataclasses.make_dataclass(kind, (), bases=(MESSAGES[kind],), namespace={"VERSION": 2},
                                            frozen=True, kw_only=True)
        assert issubclass(bumped, Message)   # make_dataclass is typed as returning a bare `type`
        with pytest.raises(BadMessage) as refused:
            bumped.unpack(payload)
        assert refused.value.reason == "wrong version"


def test_messages_are_keyword_only():
    payload = next(p for kind, p in _recorded("golden_unicycle") if kind == "cmd")
    command = Command.unpack(payload)
    # called as untyped code would call it: the refusal under test is the runtime's, not mypy's
    construct: Callable[..., object] = Command
    with pytest.raises(TypeError):
        construct(command.robot, command.tick, command.velocity)
    for cls in (*MESSAGES.values(), Scan):
        assert all(f.kw_only for f in dataclasses.fields(cls)), cls.__name__
