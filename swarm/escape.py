"""Deadlock detection and escape, an optional layer over a robot's law. Pure numpy.

The paper's law leaves a robot stuck in front of a gap narrower than about
1.4 m or in a concave pocket (Sec. VIII). This layer watches what the
robot is allowed to know, its own control point q_i, γ and the closest
points it detects (never which of them are robots), and, when it is stuck,
adds an input to the law's u until it has got away:

* detection: the robot is farther than ``far`` from γ, it moved less than
  ``progress`` towards γ over the last ``window`` seconds, and a
  detected point lies between it and γ (closer than r, on γ's side);
* escape (``method``): ``"gain"`` raises the pull towards γ (eq. 14's
  c1_γ) by up to ``gain`` times over ``ramp`` seconds, which pushes the
  robot through a narrow gap; ``"circulate"`` adds a push of ``circulation``
  m/s² along the tangent of the detected points' combined repulsion, turning
  the way that was shorter towards γ when the escape began, and holds that
  turn, which follows the boundary around a pocket (a Bug-like wall
  follower); ``"both"`` pushes first, sliding along the nearest point's
  tangent when that point lies straight ahead, and follows the boundary
  if the full push still makes no progress;
* hand-back: the layer lets go once the robot is closer to γ than it was
  when the escape began by ``release`` m, when it is within ``far`` of γ,
  when nothing it detects (closer than r) lies within 120 degrees of the
  way to γ (while following a boundary: when it detects nothing at all),
  when it is ``detour`` m farther from γ than at the start, or after
  ``timeout`` s; its window
  then starts again, so it cannot fire for another ``window`` seconds.

The state is explicit, batched over robots (``EscapeState``), passed in and
returned: a robot process keeps one row, the engine N, and both compute
the same bits (every sum runs per robot in detection order).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from swarm.law import LawParams, mu, sum_per_robot

METHODS = ("gain", "circulate", "both")


@dataclass(frozen=True)
class EscapeParams:
    """The [escape] table of a scenario (docs/contract.md); lengths m, times s."""

    enabled: bool = False
    method: str = "both"
    window: float = 10.0       # s over which progress towards γ is measured
    far: float = 4.0           # m; a flock of 20 at d = 0.8 m stays within about 2.1 m of γ
    progress: float = 0.25     # m the robot must move towards γ per window: a quarter of 0.1 m/s
    gain: float = 5.0          # largest multiple of c1_γ while escaping: a pull of 1 m/s²
    ramp: float = 20.0         # s from c1_γ to gain c1_γ
    circulation: float = 0.3   # m/s², the tangential push
    release: float = 1.0       # m closer to γ than at the start of the escape
    detour: float = 8.0        # m farther from γ than at the start of the escape
    timeout: float = 120.0     # s, the longest escape
    # s: the scenario's world.dt, the tick the durations are counted in (never
    # a sense message's dt, which comes from the network)
    dt: float = 0.1

    def ticks(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.dt)))


@dataclass(frozen=True)
class EscapeState:
    """Per-robot memory (N robots, W = window / dt ticks).

    positions (N, W, 2) m: the robot's own q of the last W steps, a ring
    indexed by ``steps % W``; steps (N,): steps since the window last
    (re)started; active (N,) bool: escaping; circling (N,) bool: following
    the boundary; turn (N,) ±1: the held sense of
    circulation; entry (N,) m: the distance to γ when the escape began;
    elapsed (N,): steps in the current escape.
    """

    positions: np.ndarray
    steps: np.ndarray
    active: np.ndarray
    circling: np.ndarray
    turn: np.ndarray
    entry: np.ndarray
    elapsed: np.ndarray

    @classmethod
    def initial(cls, n: int, params: EscapeParams) -> EscapeState:
        w = params.ticks(params.window)
        return cls(positions=np.zeros((n, w, 2)), steps=np.zeros(n, dtype=np.int64), active=np.zeros(n, dtype=bool),
                   circling=np.zeros(n, dtype=bool),
                   turn=np.ones(n), entry=np.zeros(n), elapsed=np.zeros(n, dtype=np.int64))

    @property
    def window(self) -> int:
        return self.positions.shape[1]


def _unit(v: np.ndarray) -> np.ndarray:
    """v (N, 2) scaled to length 1, or 0 where it is 0."""
    size = np.hypot(v[:, 0], v[:, 1])
    return np.where((size > 0.0)[:, None], v / np.where(size > 0.0, size, 1.0)[:, None], 0.0)


def _perp(v: np.ndarray) -> np.ndarray:
    """v (N, 2) turned by +90 degrees."""
    return np.stack([-v[:, 1], v[:, 0]], axis=1)


# cos of the angle from γ's direction within which a detected point keeps an
# escape going: 120 degrees either side, so a wall alongside still counts
BESIDE = -0.5
# |cos| of the angle between the tangent and γ's direction below which neither
# turn is clearly shorter (the trap lies straight across the way to γ)
SQUARE_ON = 0.2
# cos of the angle from γ's direction within which the nearest point lies straight ahead (30 degrees)
AHEAD = 0.866


def _turn(tangent: np.ndarray, to_gamma: np.ndarray, p_gamma: np.ndarray) -> np.ndarray:
    """The sense of circulation (N,) ±1 for tangents (N, 2) to the blocking points.

    The turn whose tangent heads more towards γ (to_gamma (N, 2) m); where
    the trap lies square across the way, the turn that keeps the robot on
    its own side of γ's path (p_gamma (2,) or (N, 2) m/s), so that
    neighbours caught in the same pocket go round it on the same side
    rather than into each other. Straight behind γ, and with γ at rest,
    the tie turns left.
    """
    towards = np.einsum("ki,ki->k", tangent, to_gamma)
    size = np.hypot(tangent[:, 0], tangent[:, 1]) * np.hypot(to_gamma[:, 0], to_gamma[:, 1])
    heading = np.broadcast_to(p_gamma, to_gamma.shape)
    # the robot's offset from γ across γ's path, q - q_gamma less its part along p_gamma
    along = np.einsum("ki,ki->k", -to_gamma, heading) / np.maximum(np.einsum("ki,ki->k", heading, heading), 1e-300)
    across = -to_gamma - along[:, None] * heading
    side = np.einsum("ki,ki->k", tangent, across)
    choice = np.where(np.abs(towards) > SQUARE_ON * size, towards, side)
    return np.where(choice < 0.0, -1.0, 1.0)


def escape_input(params: EscapeParams, gains: LawParams, state: EscapeState, q: np.ndarray, q_gamma: np.ndarray,
                 p_gamma: np.ndarray, owner: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, EscapeState]:
    """The input (N, 2) m/s² to add to the law's u, and the next state.

    q (N, 2) m: the robots' control points, world frame; q_gamma (2,) or
    (N, 2) m, p_gamma (2,) or (N, 2) m/s: the γ agent; owner (P,), points (P, 2) m: the detected closest points
    (eq. 2: only those closer than r count).
    """
    n = len(q)
    to_gamma = q_gamma - q
    distance = np.hypot(to_gamma[:, 0], to_gamma[:, 1])
    diff = points - q[owner]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    seen = dist < gains.r
    safe = np.where(dist > 0.0, dist, 1.0)
    away = np.where((seen & (dist > 0.0))[:, None], -diff / safe[:, None], 0.0)
    # nearer points weigh more: (r - |q_hat - q|) / r, 1 at contact, 0 at range
    weight = np.where(seen, (gains.r - dist) / gains.r, 0.0)
    normal = sum_per_robot(owner, away * weight[:, None], n)
    # cosine of the angle between a point and γ, as seen from the robot
    bearing = np.einsum("ki,ki->k", diff, to_gamma[owner]) / np.maximum(safe * distance[owner], 1e-300)
    blocked = np.bincount(owner, weights=(seen & (bearing > 0.0)).astype(float), minlength=n) > 0
    # while escaping, a point beside the robot still blocks: a wall it is following
    beside = np.bincount(owner, weights=(seen & (bearing > BESIDE)).astype(float), minlength=n) > 0
    detects = np.bincount(owner, weights=seen.astype(float), minlength=n) > 0

    w = state.window
    slot = state.steps % w
    oldest = state.positions[np.arange(n), slot]       # q of W steps ago, once the ring is full
    full = state.steps >= w
    moved = q - oldest
    # progress: how far the robot itself went towards γ over the window (not the
    # change of its distance to γ, which γ's own motion would swamp)
    made = np.einsum("ki,ki->k", moved, to_gamma) / np.maximum(distance, 1e-300)
    stuck = full & (distance > params.far) & (made < params.progress) & blocked

    elapsed = np.where(state.active, state.elapsed + 1, 0)
    # a robot following a boundary lets go only once it has lost it altogether
    clear = np.where(state.circling, ~detects, ~beside)
    # two robots can take each other for a boundary and circle off together: a
    # detour longer than `detour` ends the escape, as the timeout does
    let_go = state.active & ((distance < state.entry - params.release) | (distance < params.far) | clear
                             | (distance > state.entry + params.detour) | (elapsed >= params.ticks(params.timeout)))
    start = ~state.active & stuck
    active = (state.active & ~let_go) | start
    entry = np.where(start, distance, state.entry)
    elapsed = np.where(active, np.where(start, 0, elapsed), 0)
    if params.method == "circulate":
        circling = active
    elif params.method == "gain":
        circling = np.zeros(n, dtype=bool)
    else:
        # push first; a robot still stuck once the pull is at its full gain follows the boundary
        pushed = elapsed >= params.ticks(params.ramp)
        circling = active & (state.circling | (pushed & (made < params.progress)))
    tangent = _perp(normal)
    turn = np.where(circling & ~state.circling, _turn(tangent, to_gamma, p_gamma), state.turn)

    level = np.minimum(1.0, (elapsed + 1) / params.ticks(params.ramp))
    pull = np.where(active & ~circling, (params.gain - 1.0) * level * gains.c1_gamma, 0.0)
    # a boundary follower lets go of the goal while it follows: it cancels eq. (14)'s pull
    pull = np.where(circling, -gains.c1_gamma, pull)
    unit = _unit(tangent)
    # keep in touch with the boundary: drawn back towards it once the nearest point is beyond d
    nearest = np.full(n, np.inf)
    np.minimum.at(nearest, owner[seen], dist[seen])
    lost = np.clip((nearest - gains.d) / (gains.r - gains.d), 0.0, 1.0)
    inward = -_unit(normal)
    # the nearest detected point's own tangent: the obstacle the push presses the robot onto
    closest = seen & (dist == nearest[owner])
    touch = _unit(_perp(sum_per_robot(owner, np.where(closest[:, None], away, 0.0), n)))
    # slid the way of that tangent that heads towards γ (square on: the held turn)
    towards = np.einsum("ki,ki->k", touch, to_gamma)
    touch = touch * np.where(np.abs(towards) > SQUARE_ON * distance, np.sign(towards), turn)[:, None]
    # ... only where that point lies ahead, within AHEAD of the way to γ (not the sides of a gap)
    ahead = np.bincount(owner, weights=(closest & (bearing > AHEAD)).astype(float), minlength=n) > 0
    follow = turn[:, None] * unit + lost[:, None] * inward
    # `both` pushes with a slide along the boundary: pressed onto an obstacle straight ahead (a
    # lattice cell) the push alone balances its repulsion; the slide carries it into a gap
    slide = active & ~circling & ahead if params.method == "both" else np.zeros(n, dtype=bool)
    u = (pull[:, None] * -mu(-to_gamma) + np.where(circling, params.circulation, 0.0)[:, None] * follow
         + np.where(slide, params.circulation, 0.0)[:, None] * touch)

    # a robot that lets go starts a fresh window: it cannot fire again for W steps
    restart = let_go
    steps = np.where(restart, 0, state.steps + 1)
    positions = state.positions.copy()
    positions[np.arange(n), slot] = q
    return u, replace(state, positions=positions, steps=steps, active=active, circling=circling, turn=turn,
                      entry=entry, elapsed=elapsed)
