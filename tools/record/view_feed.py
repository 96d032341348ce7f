"""What `swarm view` serves: the swarm's decoded messages, as Foxglove channels.

``LiveView`` is fed checked messages (from zenoh subscribers in `swarm view`,
from a file in `swarm replay --view`), keeps only the newest of each, and on
``publish()`` logs what is new into a foxglove Context:

* ``/swarm/scene`` (foxglove.SceneUpdate) and ``/tf`` (foxglove.FrameTransforms),
  drawn by tools/record/foxglove_scene.py as `swarm export foxglove` draws them;
* ``/robot_i/scan`` (foxglove.LaserScan), one channel per robot that sends scans;
* ``/swarm/metrics`` (JSON, schema ``swarm.ViewMetrics``): numbers to plot;
* ``/swarm/events`` (foxglove.Log): the world's events.

Every message is hostile: the decoders check it (swarm/transport.py), a
state of more robots than MAX_VIEW_ROBOTS and a sense whose robot id is not
its key's or not one of the latest state's robots are dropped and counted,
and at most MAX_PENDING_EVENTS events wait between two publishes.
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable

import foxglove
import numpy as np
import zenoh
from foxglove import messages as fm
from foxglove.channels import FrameTransformsChannel, LaserScanChannel, LogChannel, SceneUpdateChannel

from swarm.keys import Keys
from swarm.messages import Event, Leader, Sense, WorldState
from swarm.tools.record.foxglove_scene import Look, Trails, frame_transforms, laser_scan, scene_update, timestamp
from swarm.transport import Drops, decoder
from swarm.world.engine import hamiltonian_of
from swarm.world.model import WorldModel
from swarm.world.scenario import Scenario

# handle(key, payload): a payload from zenoh, or from a file when the view replays one
Handle = Callable[[str, bytes | zenoh.ZBytes], None]

# A scene of more spheres than this is no longer something a person watches,
# and drawing it would cost the viewer more than a tick.
MAX_VIEW_ROBOTS = 5000
# Events between two publishes (a tick): beyond this, a burst is counted and dropped.
MAX_PENDING_EVENTS = 256
# Leader messages kept to pair a state with the leader of its own tick.
LEADER_TICKS = 8
# An event's detail as shown in the log panel: a line, not a page.
MAX_DETAIL_CHARS = 2000
WARNING_EVENTS = {"lost", "late", "stopped", "collision"}

METRICS_SCHEMA = {
    "title": "swarm.ViewMetrics",
    "type": "object",
    "properties": {
        "tick": {"type": "integer", "description": "the world's tick"},
        "time": {"type": "number", "description": "tick × dt, s"},
        "robots": {"type": "integer", "description": "robots whose process is present"},
        "min_distance": {"type": ["number", "null"], "description": "the run's min_distance so far, m"},
        "nearest": {"type": ["number", "null"],
                    "description": "this tick's smallest distance from a robot to anything it detects, m"},
        "velocity_error": {"type": ["number", "null"], "description": "max_i |p_i - p_gamma|, m/s"},
        "hamiltonian": {"type": ["number", "null"], "description": "H of eq. (22)"},
        "late": {"type": "integer", "description": "late robot-ticks so far"},
        "late_fraction": {"type": ["number", "null"],
                          "description": "late commands / live robots over the ticks since the last state"},
        "world_drops": {"type": "integer", "description": "messages the world dropped so far"},
        "view_drops": {"type": "integer", "description": "messages this view dropped so far"},
    },
}


class LiveView:
    """Decoded messages in, Foxglove channels out; see the module's docstring."""

    def __init__(self, context: foxglove.Context, scenario: Scenario | None = None, prefix: str = "swarm",
                 drops: Drops | None = None) -> None:
        self.keys = Keys(prefix)
        self.context = context
        self.scenario = scenario
        self.look = Look.of(scenario)
        self.drops = drops or Drops("view")
        # the truth a scenario implies, to sense the metrics from; None without one
        self.model = WorldModel(scenario) if scenario is not None else None
        self.scene = SceneUpdateChannel("/swarm/scene", context=context)
        self.tf = FrameTransformsChannel("/tf", context=context)
        self.metrics = foxglove.Channel("/swarm/metrics", message_encoding="json", context=context,
                                        schema=foxglove.Schema(name="swarm.ViewMetrics", encoding="jsonschema",
                                                               data=json.dumps(METRICS_SCHEMA).encode()))
        self.log = LogChannel("/swarm/events", context=context)
        self.scans: dict[int, LaserScanChannel] = {}
        self.trails = Trails()
        self.wake = threading.Event()
        self._lock = threading.Lock()
        self._state: WorldState | None = None
        self._leaders: deque[Leader] = deque(maxlen=LEADER_TICKS)
        self._senses: dict[int, Sense] = {}
        self._events: deque[Event] = deque()
        self._shown_state: WorldState | None = None
        self._shown_scan: dict[int, Sense] = {}
        self._previous: tuple[int, int] | None = None   # (tick, late so far) of the last state shown
        self.published = {"scenes": 0, "scans": 0, "events": 0}

    # ---- hand-over: called from zenoh's threads, no work ----

    def put_state(self, state: WorldState, _key: str = "") -> None:
        self._state = state
        self.wake.set()

    def put_leader(self, leader: Leader, _key: str = "") -> None:
        self._leaders.append(leader)

    def put_sense(self, sense: Sense, _key: str = "") -> None:
        with self._lock:
            self._senses[sense.robot] = sense

    def put_event(self, event: Event, key: str = "") -> None:
        with self._lock:
            if len(self._events) >= MAX_PENDING_EVENTS:
                full = True
            else:
                full = False
                self._events.append(event)
        if full:
            self.drops.add("event burst", key)

    def _check_sense(self, sense: Sense, key: str) -> str | None:
        """Its key's robot, and one the world has (once a state says how many): at most
        one kept sense, and one scan channel, per robot of the run."""
        if self.keys.robot_of(key) != sense.robot:
            return "id mismatch"
        state = self._state
        return "unknown robot" if sense.robot >= (MAX_VIEW_ROBOTS if state is None else len(state.q)) else None

    @staticmethod
    def _check_state(state: WorldState, _key: str) -> str | None:
        return "too many robots" if len(state.q) > MAX_VIEW_ROBOTS else None

    def decoders(self) -> dict[str, tuple[str, Handle]]:
        """(key expression, handle(key, payload)) per message type the view reads (swarm/keys.py)."""
        keys = self.keys
        return {"state": (keys.state, self._safe(decoder(WorldState, self.drops, self.put_state, self._check_state))),
                "leader": (keys.leader, self._safe(decoder(Leader, self.drops, self.put_leader))),
                "sense": (keys.sense("*"), self._safe(decoder(Sense, self.drops, self.put_sense, self._check_sense))),
                "event": (keys.events, self._safe(decoder(Event, self.drops, self.put_event)))}

    def _safe(self, handle: Handle) -> Handle:
        """handle, except that whatever it raises is a counted drop: one bad message never ends the view."""
        def safe(key: str, payload: bytes | zenoh.ZBytes) -> None:
            try:
                handle(key, payload)
            except Exception as e:
                self.drops.add("handler error", key, type(e).__name__)
        return safe

    # ---- publishing: the view's own thread ----

    def publish(self) -> bool:
        """Log what arrived since the last call; True if there was a new state."""
        now = time.time_ns()
        stamp = timestamp(now)
        with self._lock:
            senses = dict(self._senses)
            events = list(self._events)
            self._events.clear()
        state = self._state
        fresh = False
        if state is not None and state is not self._shown_state:
            fresh = True
            self._shown_state = state
            self._publish_state(state, senses, stamp, now)
        for robot, sense in senses.items():
            if sense.scan is not None and self._shown_scan.get(robot) is not sense:
                self._shown_scan[robot] = sense
                if robot not in self.scans:  # advertised from a robot's first scan on: robots may join late
                    self.scans[robot] = LaserScanChannel(f"/robot_{robot}/scan", context=self.context)
                if self.scans[robot].has_sinks():
                    self.scans[robot].log(laser_scan(stamp, robot, sense.scan), log_time=now)
                    self.published["scans"] += 1
        for event in events if self.log.has_sinks() else ():
            try:
                self._publish_event(event, stamp, now)
            except Exception as e:  # checked on the wire (swarm/wire.py bounds its detail), but never fatal here
                self.drops.add("unpublishable", self.keys.events, type(e).__name__)
        return fresh

    def _publish_event(self, event: Event, stamp: fm.Timestamp, now: int) -> None:
        detail = json.dumps(event.detail, default=str)[:MAX_DETAIL_CHARS] if event.detail else ""
        who = f" robot {event.robot}" if event.robot >= 0 else ""
        level = fm.LogLevel.Warning if event.kind in WARNING_EVENTS else fm.LogLevel.Info
        self.log.log(fm.Log(timestamp=stamp, name="world", level=level,
                            message=f"tick {event.tick}: {event.kind}{who} {detail}".rstrip()), log_time=now)
        self.published["events"] += 1

    def _leader_for(self, tick: int) -> Leader | None:
        leaders = list(self._leaders)
        same = [g for g in leaders if g.tick == tick]
        return same[-1] if same else (leaders[-1] if leaders else None)

    def _publish_state(self, state: WorldState, senses: dict[int, Sense], stamp: fm.Timestamp, now: int) -> None:
        q, n = state.q, len(state.q)
        leader = self._leader_for(state.tick)
        headings = np.array([float(senses[i].pose[2]) if i in senses else 0.0 for i in range(n)])
        trail = self.trails.add(q)  # kept up even unwatched, so a client that connects sees whole trails
        if self.scene.has_sinks():
            self.scene.log(scene_update(self.look, stamp, q, state.alive, None if leader is None else leader.q,
                                        headings, trail), log_time=now)
            self.published["scenes"] += 1
        if self.tf.has_sinks():
            self.tf.log(frame_transforms(stamp, q, headings), log_time=now)
        metrics = self._metrics(state, leader, self.metrics.has_sinks())
        if self.metrics.has_sinks():
            self.metrics.log(metrics, log_time=now)

    def _metrics(self, state: WorldState, leader: Leader | None, watched: bool) -> dict:
        """The numbers of METRICS_SCHEMA; the sensed ones (nearest, H) only if watched."""
        alive = state.alive.astype(bool)
        assert state.late is not None  # WorldState.__post_init__ fills an absent count with zeros
        late = int(state.late.sum())
        previous = self._previous
        fraction = None
        if previous is not None and state.tick > previous[0] and alive.any():
            fraction = (late - previous[1]) / ((state.tick - previous[0]) * int(alive.sum()))
        self._previous = (state.tick, late)
        velocity_error = hamiltonian = nearest = None
        if leader is not None and alive.any():
            velocity_error = float(np.max(np.linalg.norm(state.p[alive] - leader.p, axis=1)))
        if watched and self.model is not None and len(state.q) == len(self.model.q):
            self.model.q, self.model.p, self.model.tick = state.q, state.p, state.tick
            det = self.model.sense()
            nearest = float(det.distance.min()) if len(det.distance) else None
            if leader is not None:
                hamiltonian = hamiltonian_of(self.model.scenario, state.q, state.p, leader.q, leader.p, det)
        return {"tick": state.tick, "time": state.time, "robots": int(alive.sum()),
                "min_distance": state.min_distance if state.min_distance >= 0 else None, "nearest": nearest,
                "velocity_error": velocity_error, "hamiltonian": hamiltonian, "late": late,
                "late_fraction": fraction, "world_drops": int(sum(state.drops.values())),
                "view_drops": int(sum(self.drops.as_dict().values()))}
