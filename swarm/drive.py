"""Drive models: what a robot's body is and how its command moves it. Pure numpy.

One class per model (as VMAS keeps each in vmas/simulator/dynamics/), each
carrying every operation the rest of the code needs of it, so that no module
asks which model it has:

* the robot's tick (swarm/step.py): the point the law controls, from the
  body's state (`control_points`), and the command the drive takes for the
  law's velocity p_i (`command`);
* the world (world/model.py): the headings robots start with
  (`initial_headings`) and one tick's motion under the commands (`move`),
  counting the robot-ticks each of the drive's own limits clipped
  (`saturation` names them; `clipped` counts them in recorded commands);
* the messages (swarm/messages.py): which models a command may be for
  (`DRIVES`) and what its velocity means (`carries`);
* scenario validation and the scene: whether the model needs laser sensing
  (`lidar_only`) and whether its heading is worth drawing (`heading`).

The kernels (eq. 30-32) are in swarm/kinematics.py. Adding a model is one
class here and one entry in `DRIVES`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Protocol

import numpy as np

from swarm.kinematics import integrate_unicycle, offset_point, saturate, wheel_command
from swarm.limits import clamp_speed


@dataclass(frozen=True)
class Motion:
    """One tick's move of N robots, world frame: body centres (N, 2) m, headings
    (N,) rad and the body centres' velocities (N, 2) m/s; how many robots the
    run's max_speed slowed (`speed_clamped`), and how many hit each of the
    drive's own limits (`saturated`, by the names in `Drive.saturation`)."""

    centres: np.ndarray
    headings: np.ndarray
    velocities: np.ndarray
    speed_clamped: int = 0
    saturated: dict[str, int] = field(default_factory=dict)


class Drive(Protocol):
    """What a drive model is to the tick, the world, the messages and the scene."""

    name: ClassVar[str]          # robots.model in a scenario, Command.model on the wire
    carries: ClassVar[str]       # what a command's velocity is, for the contract
    heading: ClassVar[bool]      # the body has a heading the scene draws
    lidar_only: ClassVar[bool]   # the model runs with laser sensing only
    saturation: ClassVar[tuple[str, ...]]   # the drive's own limits the world counts hits of

    @classmethod
    def of(cls, offset: float, v_max: float, omega_max: float) -> Drive:
        """The model with a scenario's robots.offset (m), v_max (m/s), omega_max (rad/s)."""
        ...

    def control_points(self, centres: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """q_i (N, 2) m, world frame: the point the law controls, of body centres (N, 2) m
        with headings (N,) rad."""
        ...

    def command(self, p: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """The command (N, 2) that moves the control points with the law's velocity p (N, 2) m/s."""
        ...

    def initial_headings(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """The headings (count,) rad robots start with; drawn from rng only if the model has any."""
        ...

    def move(self, centres: np.ndarray, headings: np.ndarray, command: np.ndarray, dt: float,
             max_speed: float) -> Motion:
        """Every robot moved for dt (s) by its command (N, 2), within the drive's limits and
        the run's max_speed (m/s) where the command is a velocity."""
        ...

    def clipped(self, commands: np.ndarray) -> dict[str, int]:
        """How many of these commands (K, 2) each of the drive's own limits would clip."""
        ...


@dataclass(frozen=True)
class Point(Drive):
    """A double integrator (the particles of Sec. VI): the law controls the body
    centre, and the command is the velocity p_i itself, m/s, world frame."""

    name: ClassVar[str] = "point"
    carries: ClassVar[str] = "p_i in m/s"
    heading: ClassVar[bool] = False
    lidar_only: ClassVar[bool] = False
    saturation: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def of(cls, offset: float, v_max: float, omega_max: float) -> Point:
        return cls()

    def control_points(self, centres: np.ndarray, headings: np.ndarray) -> np.ndarray:
        return centres

    def command(self, p: np.ndarray, headings: np.ndarray) -> np.ndarray:
        return p

    def initial_headings(self, rng: np.random.Generator, count: int) -> np.ndarray:
        # facing +x; nothing drawn, so a point run's generator stays where spawning left it
        return np.zeros(count)

    def move(self, centres: np.ndarray, headings: np.ndarray, command: np.ndarray, dt: float,
             max_speed: float) -> Motion:
        """The semi-implicit Euler world half: q <- q + p dt, p clamped to max_speed."""
        p, fast = clamp_speed(command, max_speed)
        return Motion(centres + p * dt, headings, p, speed_clamped=int(fast.sum()))

    def clipped(self, commands: np.ndarray) -> dict[str, int]:
        return {}


@dataclass(frozen=True)
class Unicycle(Drive):
    """The Kobuki of Sec. VII (eq. 30-32): the law controls the point `offset` (l, m)
    ahead of the axle centre, and the command is the wheel command (v m/s,
    omega rad/s) of eq. (32). The world clips it to v_max (m/s) and omega_max
    (rad/s), which a robot process does not know (infinite there: it never clips)."""

    offset: float
    v_max: float = math.inf
    omega_max: float = math.inf

    name: ClassVar[str] = "unicycle"
    carries: ClassVar[str] = "(v m/s, omega rad/s)"
    heading: ClassVar[bool] = True
    lidar_only: ClassVar[bool] = True
    saturation: ClassVar[tuple[str, ...]] = ("v", "omega")

    @classmethod
    def of(cls, offset: float, v_max: float, omega_max: float) -> Unicycle:
        return cls(offset, v_max, omega_max)

    def control_points(self, centres: np.ndarray, headings: np.ndarray) -> np.ndarray:
        return offset_point(centres, headings, self.offset)

    def command(self, p: np.ndarray, headings: np.ndarray) -> np.ndarray:
        return wheel_command(p, headings, self.offset)

    def initial_headings(self, rng: np.random.Generator, count: int) -> np.ndarray:
        return rng.uniform(-np.pi, np.pi, count)

    def move(self, centres: np.ndarray, headings: np.ndarray, command: np.ndarray, dt: float,
             max_speed: float) -> Motion:
        """(v, omega) clipped to the wheel limits and held for dt, along the exact arc;
        the body centre's velocity is v along the new heading."""
        w, v_hit, omega_hit = saturate(command, self.v_max, self.omega_max)
        centres, headings = integrate_unicycle(centres, headings, w, dt)
        velocities = w[:, :1] * np.stack([np.cos(headings), np.sin(headings)], axis=1)
        return Motion(centres, headings, velocities, saturated={"v": int(v_hit.sum()), "omega": int(omega_hit.sum())})

    def clipped(self, commands: np.ndarray) -> dict[str, int]:
        _, v_hit, omega_hit = saturate(commands, self.v_max, self.omega_max)
        return {"v": int(v_hit.sum()), "omega": int(omega_hit.sum())}


# Every drive model, by name. **contract** (Command.model, robots.model)
DRIVES: dict[str, type[Drive]] = {cls.name: cls for cls in (Point, Unicycle)}
MODELS = tuple(DRIVES)


def make_drive(model: str, offset: float, v_max: float = math.inf, omega_max: float = math.inf) -> Drive:
    """The drive of robots.model with its parameters (robots.offset m, robots.v_max m/s,
    robots.omega_max rad/s); those a model has no use for are ignored. The
    scenario loaders have already refused an unknown name (KeyError here)."""
    return DRIVES[model].of(offset, v_max, omega_max)
