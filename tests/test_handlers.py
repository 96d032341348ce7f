"""Every handler of the robot and the world, driven with arbitrary messages that decode:
nothing raises, nothing moves faster than max_speed or leaves the world."""

import numpy as np
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from processes import Outbox

from swarm.keys import Keys
from swarm.law import LawParams
from swarm.limits import Limits
from swarm.messages import BadMessage, Command, Leader, Scan, Sense
from swarm.robot import Brain, RobotNode
from swarm.step import RobotSpec
from swarm.transport import Drops
from swarm.world.scenario import Overrides, load_scenario
from swarm.world.server import WorldServer

finite = st.floats(allow_nan=False, allow_infinity=False)
ticks = st.integers(0, 2**64 - 1)
vec = lambda n: arrays(float, (n,), elements=finite)  # noqa: E731


leaders = st.builds(lambda tick, q, p: Leader(tick=tick, time=0.0, q=q, p=p), ticks, vec(2), vec(2))


@st.composite
def senses(draw, robot=0):
    scan = None
    if draw(st.booleans()):
        beams = draw(st.integers(1, 64))
        scan = Scan(start=draw(finite), increment=draw(st.floats(1e-6, 1.0)), range_min=0.0,
                    range_max=draw(st.floats(0.1, 10.0)),
                    ranges=draw(arrays(np.float32, (beams,), elements=st.floats(0.0, 10.0, width=32))))
    k = draw(st.integers(0, 4))
    return Sense(robot=robot, tick=draw(ticks), time=draw(finite), dt=draw(st.floats(1e-9, 1e9)), pose=draw(vec(3)),
                 velocity=draw(vec(2)), points=draw(arrays(float, (k, 2), elements=finite)), scan=scan,
                 leader=draw(st.none() | leaders))


def _decoded(message):
    try:
        return type(message).unpack(message.pack())
    except BadMessage:
        return None


@settings(max_examples=150, deadline=None)
@given(st.lists(senses(), min_size=1, max_size=12), st.sampled_from(["point", "unicycle"]))
def test_the_robot_survives_anything_that_decodes(messages, model):
    spec = RobotSpec("sakai", LawParams(), model=model, limits=Limits(max_speed=1.0))
    out = Outbox()
    node = RobotNode(Brain(0, spec), out, False, Drops("test"), "k")
    for message in messages:
        message = _decoded(message)
        if isinstance(message, Sense):
            node.on_sense(message, "k")
    node.watchdog(0.0)
    for command in out.sent:
        assert np.all(np.isfinite(command.velocity))
    assert np.all(np.isfinite(node.brain.p)) and np.hypot(*node.brain.p) <= 1.0 + 1e-12


commands = st.builds(lambda robot, tick, v: Command(robot=robot, tick=tick, velocity=v),
                     st.integers(0, 9), st.integers(0, 8), vec(2))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(st.one_of(commands, leaders), max_size=6), min_size=1, max_size=6))
def test_the_world_survives_anything_that_decodes(per_tick):
    scenario = load_scenario("faults", Overrides(duration=1.0))
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(config) as session:
        keys = Keys("handlers")
        server = WorldServer(scenario, session, keys, "realtime", 0.1)
        server.alive[:] = True
        model = server.model
        for k, messages in enumerate(per_tick):
            model.snapshot()
            with server.lock:
                server.current_tick, server.pending, server.delayed = k, {}, {}
            for message in messages:
                message = _decoded(message)
                if isinstance(message, Command):
                    key = keys.cmd(message.robot)
                    if server._admit_command(key) is None and server._check_command(message, key) is None:
                        server._on_command(message, key)
                elif isinstance(message, Leader):
                    server._on_leader(message, keys.leader)
            model.step(server.velocities(k, server.pending, server.delayed, server.alive.copy()))
            assert np.all(np.isfinite(model.q)) and np.all(np.isfinite(model.p))
            assert np.all(np.hypot(*model.p.T) <= scenario.robots.max_speed + 1e-12)
            assert np.all(np.abs(model.q) <= 1e4)


@given(st.lists(st.integers(0, 10**12), max_size=50))
def test_latency_bins_are_numpys_searchsorted(latencies_ns):
    """The world's histogram bins a latency with bisect; the twin is numpy's searchsorted."""
    from swarm.world.server import LatencyHistogram
    histogram, twin = LatencyHistogram(), np.zeros(len(LatencyHistogram.EDGES_MS) + 1, dtype=np.int64)
    for ns in latencies_ns:
        histogram.add(ns)
        twin[np.searchsorted(LatencyHistogram.EDGES_MS, ns / 1e6)] += 1
    np.testing.assert_array_equal(histogram.counts, twin)


@given(arrays(float, st.tuples(st.integers(0, 6), st.just(2)),
              elements=st.one_of(finite, st.just(np.nan), st.just(np.inf), st.just(-np.inf),
                                 st.floats(-2e4, 2e4))))
def test_within_is_the_elementwise_test(points):
    """swarm.limits.within by two reductions; the twin tests every coordinate."""
    from swarm.limits import within
    limits = Limits()
    (x0, y0), (x1, y1) = limits.bounds
    x, y = points[:, 0], points[:, 1]
    twin = bool(np.all((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)))
    assert within(points, limits) == twin
    assert within(points[:1].reshape(-1), limits) == (len(points) == 0 or
                                                     bool(x0 <= x[0] <= x1 and y0 <= y[0] <= y1))
