"""Message round trips and the validation every receiver relies on."""

import math
from typing import Any

import msgpack
import numpy as np
import pytest
from conftest import encode_array

from swarm.messages import MAX_ELEMENTS, BadMessage, Command, Event, Leader, Sense, WorldState


def _sense(**kw: Any) -> Sense:
    base: dict[str, Any] = dict(robot=3, tick=7, time=0.7, dt=0.1, pose=np.array([1.0, 2.0, 0.5]),
                velocity=np.array([0.1, -0.2]), points=np.array([[1.5, 2.0], [0.3, 0.4]]))
    base.update(kw)
    return Sense(**base)


def test_round_trips_are_exact():
    s = _sense()
    back = Sense.unpack(s.pack())
    assert back.robot == 3 and back.tick == 7 and back.stamp_ns == s.stamp_ns
    assert np.array_equal(back.points, s.points) and np.array_equal(back.pose, s.pose)
    c = Command(robot=2, tick=9, velocity=np.array([math.pi, -1e-300]))
    assert np.array_equal(Command.unpack(c.pack()).velocity, c.velocity)
    lead = Leader(tick=1, time=0.1, q=np.array([0.01, 0.0]), p=np.array([0.1, 0.0]))
    assert np.array_equal(Leader.unpack(lead.pack()).q, lead.q)
    w = WorldState(tick=4, time=0.4, q=np.zeros((5, 2)), p=np.ones((5, 2)), alive=np.ones(5, np.uint8),
                   min_distance=0.5, drops={"not msgpack": 2})
    assert WorldState.unpack(w.pack()).drops == {"not msgpack": 2}
    e = Event(kind="lost", tick=3, robot=1, detail={"x": 1})
    assert Event.unpack(e.pack()) == e


def _raw(message) -> dict:
    return msgpack.unpackb(message.pack())


@pytest.mark.parametrize("mutate, reason", [
    (lambda o: o.update(v=2), "wrong version"),
    (lambda o: o.update(type="cmd"), "wrong type"),
    (lambda o: o.pop("tick"), "missing field"),
    (lambda o: o.update(tick="7"), "bad field"),
    (lambda o: o.update(tick=True), "bad field"),
    (lambda o: o.update(robot=-1), "bad field"),
    (lambda o: o.update(time=float("nan")), "not finite"),
    (lambda o: o.update(points=encode_array(np.array([[np.inf, 0.0]]))), "not finite"),
    (lambda o: o.update(points=encode_array(np.zeros((2, 3)))), "bad field"),
    (lambda o: o.update(points=encode_array(np.zeros((2, 2), np.float32))), "bad field"),
    (lambda o: o["points"].update(data=o["points"]["data"][:-3]), "bad field"),
    (lambda o: o["points"].update(shape=[MAX_ELEMENTS, 2]), "too large"),
    (lambda o: o.update(dt=0.0), "bad field"),
])
def test_bad_sense_messages_are_refused_with_a_reason(mutate, reason):
    raw = _raw(_sense())
    mutate(raw)
    with pytest.raises(BadMessage) as info:
        Sense.unpack(msgpack.packb(raw))
    assert info.value.reason == reason


@pytest.mark.parametrize("payload, reason", [
    (b"\xc1\xff\x00garbage", "not msgpack"),
    (Command(robot=1, tick=1, velocity=np.zeros(2)).pack()[:-4], "not msgpack"),
    (msgpack.packb([1, 2, 3]), "not a map"),
    (msgpack.packb({"v": 1}), "wrong type"),
    (b"", "not msgpack"),
])
def test_garbage_is_refused(payload, reason):
    with pytest.raises(BadMessage) as info:
        Command.unpack(payload)
    assert info.value.reason == reason
