"""The live view's parts without processes: links against the all-pairs twin, trails,
hostile messages dropped and counted before they cost anything, and the
layout file in step with what the view serves."""

import json
from pathlib import Path

import foxglove
import msgpack
import numpy as np
from foxglove import messages as fm
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm.keys import Keys
from swarm.messages import Event, Leader, Sense, WorldState
from swarm.tools.record.foxglove_scene import Look, Trails, links, scene_update, timestamp
from swarm.tools.record.view_feed import MAX_PENDING_EVENTS, MAX_VIEW_ROBOTS, METRICS_SCHEMA, LiveView
from swarm.tools.record.view_layout import layout_text, topics
from swarm.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
KEYS = Keys()


def _pairs_loop(q: np.ndarray, r: float) -> set[tuple[int, int]]:
    return {(i, j) for i in range(len(q)) for j in range(i + 1, len(q)) if np.hypot(*(q[i] - q[j])) < r}


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(0, 30), st.just(2)), elements=st.floats(-5, 5)),
       st.floats(0.05, 4.0))
def test_links_are_the_pairs_closer_than_r(q, r):
    assert {tuple(p) for p in links(q, r).tolist()} == _pairs_loop(q, r)


def test_trails_keep_the_last_ticks_and_start_over_when_robots_change():
    trails = Trails(ticks=3)
    for k in range(5):
        trail = trails.add(np.full((2, 2), float(k)))
    assert trail.shape == (3, 2, 2) and trail[:, 0, 0].tolist() == [2.0, 3.0, 4.0]
    assert trails.add(np.zeros((3, 2))).shape == (1, 3, 2)


def _decoded(payload: bytes, schema) -> dict:
    """A message read back with protobuf itself, from the FileDescriptorSet the SDK
    ships as the channel's schema."""
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    kind = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return json_format.MessageToDict(kind.FromString(payload), preserving_proto_field_name=True)


def test_a_scene_has_every_robot_its_heading_the_links_the_leader_and_the_obstacles():
    scenario = load_scenario("kobuki")                          # unicycles, one cylinder
    q = np.array([[0.0, 0.0], [0.3, 0.0], [5.0, 5.0]])
    trails = Trails()
    trails.add(q - 0.1)
    update = scene_update(Look.of(scenario), timestamp(0), q, np.array([1, 0, 1], np.uint8), np.array([1.0, 2.0]),
                          np.array([0.0, np.pi / 2, 0.0]), trails.add(q))
    entities = {e["id"]: e for e in _decoded(update.encode(), fm.SceneUpdate.get_schema())["entities"]}
    assert set(entities) == {"robots", "links", "trails", "headings", "leader", "obstacles"}
    assert len(entities["robots"]["spheres"]) == 3
    assert len(entities["headings"]["arrows"]) == 3
    assert len(entities["links"]["lines"][0]["points"]) == 2    # the one pair closer than r: its two ends
    assert len(entities["trails"]["lines"]) == 3
    assert len(entities["trails"]["lines"][0]["points"]) == 2
    assert len(entities["leader"]["cubes"]) == 1
    assert len(entities["obstacles"]["cylinders"]) == len(scenario.obstacles)
    colours = [s["color"] for s in entities["robots"]["spheres"]]
    assert colours[0] == colours[2] != colours[1]                # robot 1's process is gone: grey


def _state(n: int, tick: int = 1) -> WorldState:
    return WorldState(tick=tick, time=0.1 * tick, q=np.zeros((n, 2)), p=np.zeros((n, 2)), alive=np.ones(n, np.uint8))


def test_hostile_messages_are_dropped_and_counted_before_they_are_drawn():
    view = LiveView(foxglove.Context())
    handle = {kind: h for kind, (_, h) in view.decoders().items()}
    handle["state"](KEYS.state, b"\xc1 not msgpack")
    handle["state"](KEYS.state, b"x" * (WorldState.MAX_BYTES + 1))
    handle["state"](KEYS.state, _state(MAX_VIEW_ROBOTS + 1).pack())
    sense = Sense(robot=4, tick=1, time=0.1, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.zeros((0, 2)))
    handle["sense"](KEYS.sense(3), sense.pack())                         # robot 4's message on robot 3's key
    far = Sense(robot=MAX_VIEW_ROBOTS, tick=1, time=0.1, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2),
                points=np.zeros((0, 2)))
    handle["sense"](KEYS.sense(MAX_VIEW_ROBOTS), far.pack())
    bad_leader = msgpack.packb({"v": 1, "type": "leader", "tick": 1, "time": 0.1, "stamp_ns": 0,
                                "q": {"dtype": "<f8", "shape": [2], "data": np.array([np.nan, 0.0]).tobytes()},
                                "p": {"dtype": "<f8", "shape": [2], "data": np.zeros(2).tobytes()}})
    handle["leader"](KEYS.leader, bad_leader)
    for k in range(MAX_PENDING_EVENTS + 10):
        handle["event"](KEYS.events, Event(kind="late", tick=k, robot=0).pack())
    drops = view.drops.as_dict()
    assert drops["not msgpack"] == 1 and drops["too large"] == 1 and drops["too many robots"] == 1
    assert drops["id mismatch"] == 1 and drops["unknown robot"] == 1 and drops["not finite"] == 1
    assert drops["event burst"] == 10
    assert view.publish() is False                                       # no state got through
    assert view.published["events"] == 0                                 # nobody watches: nothing drawn
    handle["state"](KEYS.state, _state(3).pack())
    beyond = Sense(robot=3, tick=1, time=0.1, dt=0.1, pose=np.zeros(3), velocity=np.zeros(2), points=np.zeros((0, 2)))
    handle["sense"](KEYS.sense(3), beyond.pack())                        # a fourth robot in a run of three
    assert view.drops.as_dict()["unknown robot"] == 2
    handle["leader"](KEYS.leader, Leader(tick=1, time=0.1, q=np.zeros(2), p=np.ones(2)).pack())
    assert view.publish() is True and view.publish() is False            # a state is drawn once


def test_metrics_follow_the_states_late_counts():
    view = LiveView(foxglove.Context(), load_scenario("free"))
    assert view.scenario is not None and view.model is not None   # given a scenario, the view has both
    n = view.scenario.robots.count
    first = view._metrics(_state(n, 10), None, True)
    later = WorldState(tick=12, time=1.2, q=view.model.q.copy(), p=np.ones((n, 2)), alive=np.ones(n, np.uint8),
                       late=np.full(n, 1, np.uint32))
    metrics = view._metrics(later, Leader(tick=12, time=1.2, q=np.zeros(2), p=np.zeros(2)), True)
    assert first["late_fraction"] is None and metrics["late"] == n
    assert metrics["late_fraction"] == 0.5                                # n late of n robots × 2 ticks
    assert metrics["velocity_error"] == np.sqrt(2) and metrics["hamiltonian"] > 0
    assert set(metrics) == set(METRICS_SCHEMA["properties"])


def test_the_layout_file_is_the_generated_one_and_shows_only_what_the_view_serves():
    assert (ROOT / "deploy" / "foxglove-layout.json").read_text() == layout_text()
    text = layout_text()
    shown = set(topics())
    named = {t for t in shown if f'"{t}' in text}
    assert named == shown
    fields = {v.split(".", 1)[1] for v in _values(json.loads(text)) if v.startswith("/swarm/metrics.")}
    assert fields and fields <= set(METRICS_SCHEMA["properties"])


def _values(node):
    if isinstance(node, dict):
        for v in node.values():
            yield from _values(v)
    elif isinstance(node, list):
        for v in node:
            yield from _values(v)
    elif isinstance(node, str):
        yield node
