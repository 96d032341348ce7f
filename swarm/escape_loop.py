"""The per-robot scalar twin of swarm/escape.py, written independently as its oracle.

Plain Python floats and the math module: one robot, its detected points a
list of (x, y), its memory a dict. Tests hold the batched layer to it.
"""

from __future__ import annotations

import math
from typing import Any

from swarm.escape import AHEAD, BESIDE, SQUARE_ON, EscapeParams
from swarm.law import LawParams


def initial_memory(params: EscapeParams) -> dict[str, Any]:
    window = max(1, int(round(params.window / params.dt)))
    return {"ring": [(0.0, 0.0)] * window, "steps": 0, "active": False, "circling": False, "turn": 1.0,
            "entry": 0.0, "elapsed": 0}


def _ticks(params: EscapeParams, seconds: float) -> int:
    return max(1, int(round(seconds / params.dt)))


def _unit(x: float, y: float) -> tuple[float, float]:
    size = math.hypot(x, y)
    return (x / size, y / size) if size > 0.0 else (0.0, 0.0)


def escape_one(params: EscapeParams, gains: LawParams, memory: dict[str, Any], q: tuple[float, float],
               q_gamma: tuple[float, float], p_gamma: tuple[float, float],
               points: list[tuple[float, float]]) -> tuple[tuple[float, float], dict[str, Any]]:
    """One robot's escape input (m/s²) and its next memory."""
    gx, gy = q_gamma[0] - q[0], q_gamma[1] - q[1]
    distance = math.hypot(gx, gy)
    normal = [0.0, 0.0]
    blocked = beside = detects = False
    nearest = math.inf
    for px, py in points:
        dx, dy = px - q[0], py - q[1]
        dist = math.hypot(dx, dy)
        if not dist < gains.r:
            continue
        detects = True
        nearest = min(nearest, dist)
        if dist > 0.0:
            weight = (gains.r - dist) / gains.r
            normal[0] -= dx / dist * weight
            normal[1] -= dy / dist * weight
        cos = (dx * gx + dy * gy) / max((dist if dist > 0.0 else 1.0) * distance, 1e-300)
        blocked |= cos > 0.0
        beside |= cos > BESIDE

    # the nearest points' own tangent, and whether one of them lies ahead (within AHEAD of γ)
    cx = cy = 0.0
    ahead = False
    for px, py in points:
        dx, dy = px - q[0], py - q[1]
        dist = math.hypot(dx, dy)
        if not (dist < gains.r and dist == nearest):
            continue
        if dist > 0.0:
            cx, cy = cx - dx / dist, cy - dy / dist
        ahead |= (dx * gx + dy * gy) / max((dist if dist > 0.0 else 1.0) * distance, 1e-300) > AHEAD

    window = len(memory["ring"])
    old = memory["ring"][memory["steps"] % window]
    made = ((q[0] - old[0]) * gx + (q[1] - old[1]) * gy) / max(distance, 1e-300)
    stuck = memory["steps"] >= window and distance > params.far and made < params.progress and blocked

    active, circling, turn = memory["active"], memory["circling"], memory["turn"]
    entry, elapsed = memory["entry"], memory["elapsed"] + 1 if memory["active"] else 0
    let_go = False
    if active:
        clear = not detects if circling else not beside
        let_go = (distance < entry - params.release or distance < params.far or clear
                  or distance > entry + params.detour or elapsed >= _ticks(params, params.timeout))
        if let_go:
            active, circling, elapsed = False, False, 0
    elif stuck:
        active, entry, elapsed = True, distance, 0
    if not active:
        circling = False
    elif params.method == "circulate":
        circling = True
    elif params.method == "both":
        circling = memory["circling"] or (elapsed >= _ticks(params, params.ramp) and made < params.progress)
    tx, ty = -normal[1], normal[0]
    if circling and not memory["circling"]:
        towards = tx * gx + ty * gy
        if abs(towards) > SQUARE_ON * math.hypot(tx, ty) * distance:
            choice = towards
        else:
            hx, hy = p_gamma
            along = (-gx * hx - gy * hy) / max(hx * hx + hy * hy, 1e-300)
            choice = tx * (-gx - along * hx) + ty * (-gy - along * hy)
        turn = -1.0 if choice < 0.0 else 1.0

    ux = uy = 0.0
    # mu(q - q_gamma) of eq. (14)
    root = math.sqrt(1.0 + gx * gx + gy * gy)
    mux, muy = -gx / root, -gy / root
    if active and not circling:
        level = min(1.0, (elapsed + 1) / _ticks(params, params.ramp))
        pull = (params.gain - 1.0) * level * gains.c1_gamma
        ux, uy = -pull * mux, -pull * muy
        if params.method == "both" and ahead:
            sx, sy = _unit(-cy, cx)
            towards = sx * gx + sy * gy
            sense = (1.0 if towards > 0.0 else -1.0) if abs(towards) > SQUARE_ON * distance else turn
            ux += params.circulation * sense * sx
            uy += params.circulation * sense * sy
    elif circling:
        ux, uy = gains.c1_gamma * mux, gains.c1_gamma * muy
        lost = min(1.0, max(0.0, (nearest - gains.d) / (gains.r - gains.d)))
        ax, ay = _unit(tx, ty)
        nx, ny = _unit(*normal)
        ux += params.circulation * (turn * ax - lost * nx)
        uy += params.circulation * (turn * ay - lost * ny)

    ring = list(memory["ring"])
    ring[memory["steps"] % window] = (q[0], q[1])
    return (ux, uy), {"ring": ring, "steps": 0 if let_go else memory["steps"] + 1, "active": active,
                      "circling": circling, "turn": turn, "entry": entry, "elapsed": elapsed if active else 0}
