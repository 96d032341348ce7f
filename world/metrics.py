"""Run metrics (docs/contract.md, "Output files"). Pure numpy.

``MetricsTracker.observe`` is fed the detections of every state after the
initial one, whether they come from the in-process engine or the world server.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# A particle has no body: two of them "collide" when their centres come
# closer than this (docs/contract.md).
PARTICLE_CONTACT = 1e-3


class MetricsTracker:
    def __init__(self, robots: int, radius: float) -> None:
        self.robots = robots
        self.radius = radius
        self.min_distance = float("inf")
        self.collisions = 0
        self.ticks = 0
        self._contacts: set[tuple[int, int]] = set()
        # contacts that began at the last observed state: (robot, object id)
        self.new_contacts: list[tuple[int, int]] = []

    def observe(self, owner: np.ndarray, obj: np.ndarray, distance: np.ndarray,
                inside: np.ndarray) -> None:
        """One state's detections (see world.sensing.Detections)."""
        self.ticks += 1
        if len(distance):
            self.min_distance = min(self.min_distance, float(np.min(distance)))
        touching = inside | (distance < max(self.radius, PARTICLE_CONTACT))
        contacts = set()
        if touching.any():   # mostly nobody touches anything: no lists to make
            for a, b in zip(owner[touching].tolist(), obj[touching].tolist(), strict=True):
                # A robot pair is one contact, whichever of the two reports it.
                contacts.add((min(a, b), max(a, b)) if b < self.robots else (a, b))
        self.new_contacts = sorted(contacts - self._contacts) if contacts or self._contacts else []
        self.collisions += len(self.new_contacts)
        self._contacts = contacts

    def summary(self, q: np.ndarray, p: np.ndarray, q_gamma: np.ndarray,
                p_gamma: np.ndarray) -> dict[str, Any]:
        """The metrics object, given the final state."""
        return {
            "robots": self.robots,
            "ticks": self.ticks,
            "min_distance": self.min_distance if np.isfinite(self.min_distance) else None,
            "collisions": self.collisions,
            "final_velocity_error": _finite(np.max(np.linalg.norm(p - p_gamma, axis=1))),
            "final_position_error": _finite(np.max(np.linalg.norm(q - q_gamma, axis=1))),
        }


def _finite(x: float) -> float | None:
    """A metric as JSON can carry it: None where it is not a number (e.g. the
    final errors of a run whose leader was never heard, which have no gamma)."""
    return float(x) if np.isfinite(x) else None
