"""Frozen mission configurations (one dataclass per mission, units in the field comments).

Every environment constructor keyword maps onto a field of its mission's config; unknown keys are
rejected with a :class:`ValueError` that lists the valid ones, and ranges are checked in
``__post_init__``. Pickling an environment stores the config alone.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .embodiment import EMBODIMENTS
from .fields import (
    boolean,
    box,
    choice,
    integer,
    optional,
    positive,
    real,
    rule,
    text,
    validate_fields,
)

__all__ = ["GroundConfig", "config_from_kwargs", "REALISM_HARD", "EXPERT_SATURATIONS", "CONTACTS",
           "STALL_ESCAPES", "SOLID_AND_STALL"]

#: the kwargs issue 24's revisions add to every ground mission (``<mission>_v1``, ``escort_v2``):
#: solid contacts and the stall supervisor
SOLID_AND_STALL = dict(contacts="solid", stall_escape="tangent")

#: values of ``stall_escape``: "none", the thesis' behaviour (a stalled robot waits); "tangent",
#: the stall supervisor (:class:`~nsb_gym.envs.core.supervisor.StallSupervisor`)
STALL_ESCAPES = ("none", "tangent")

#: values of ``contacts`` (see :class:`GroundConfig` and :mod:`nsb_gym.envs.core.world`)
CONTACTS = ("soft", "solid")

#: values of ``expert_saturation`` (see :class:`GroundConfig`)
EXPERT_SATURATIONS = ("robot", "uniform")

#: most past actions an observation lists (``obs_history``)
MAX_OBS_HISTORY = 64
#: most neighbours or obstacles an observation lists (``n_neighbours``, ``n_obstacles``)
MAX_LISTED = 64

#: realism options switched on by every mission's "hard" variant (thesis 4.4.1 numbers)
REALISM_HARD = dict(
    drive="unicycle",
    wheel_quantization=True,
    position_noise=0.005,
    heading_noise=float(np.deg2rad(1.0)),
    command_period=0.12,
    packet_loss=0.05,
    command_delay=1,
)


@dataclass(frozen=True)
class GroundConfig:
    """Options shared by the Khepera II ground missions (4.4.1). Units: m, s, rad.

    Realism options (off by default, thesis 4.4.1): wheel-speed quantization (0.8 cm/s, 9 deg/s),
    Gaussian position / heading measurement noise (std, m / rad), a command period different from
    the 0.1 s measurement period (the thesis' Bluetooth link: 0.12 s), lost command packets (the
    robot keeps its previous command) and a command delay in control steps.

    Model errors (off by default; the NSB expert models neither): ``drift_speed``, a current that
    adds a velocity of that speed to every robot, in a direction drawn per episode from the env's
    generator (turning once per ``drift_period`` s if given); ``gain_spread``, a per-robot actuator
    gain drawn per episode in [1 - s, 1 + s] that scales the robot's body velocity and turn rate.
    Both are drawn right after the initial state, only when enabled. ``velocity_lag`` (s): the
    body velocities and turn rates follow the drive's through a first-order lag (exact per
    physics sub-step: ``v += (1 - exp(-dt / tau)) (v_drive - v)``), from rest at each reset;
    with ``command_delay`` it is the issue's actuator lag.
    """

    n_robots: int = 6
    variant: str = ""
    duration: float = 40.0  # s of simulated time before truncation
    dt: float = 0.1  # s, control (and measurement) period
    n_substeps: int = 10  # physics steps per control step
    arena: tuple = (-0.2, -0.2, 2.4, 2.4)  # (xmin, ymin, xmax, ymax) m, walls
    robot_radius: float = 0.04  # m, Khepera II
    max_speed: float = 0.40  # m/s, linear saturation
    max_turn_rate: float = float(np.pi)  # rad/s, 180 deg/s
    drive: str = "unicycle"  # "unicycle" (point-offset heading control) or "holonomic"
    heading_offset: float = 0.01  # m, point-offset distance b of the heading controller
    wheel_quantization: bool = False
    position_noise: float = 0.0  # m, std of measured positions
    heading_noise: float = 0.0  # rad, std of measured headings
    command_period: float | None = None  # s; None = dt
    packet_loss: float = 0.0  # probability a robot's command packet is lost in a step
    command_delay: int = 0  # control steps between a command and its application
    expert_in_obs: bool = False  # append the agent's NSB expert action to its observation
    obs_history: int = 0  # append the agent's last k actions (newest first) to its observation
    n_neighbours: int = 3  # neighbours listed in each observation
    n_obstacles: int = 2  # obstacles listed in each observation
    contact_penalty: float = 1.0  # reward per new contact
    agent_reward: bool = False  # per-agent rewards: the agent's own task errors plus the team terms
    reward_weights: dict | None = None  # task -> weight, over the mission's (see its Reward)
    remove_failed: bool = False  # PettingZoo removal semantics for lost robots
    # obstacle supervisor (thesis 4.1.7; see nsb_gym.envs.core.supervisor): the defaults are the
    # literal rule, one closest obstacle per robot, active only inside the safe distance
    obstacle_levels: int = 1  # priority levels: each robot's closest obstacle, second closest...
    braking: bool = False  # rows between d and the activation range hold it while approaching
    activation_range: float | None = None  # m, robot-robot rows become active below; None: at d
    obstacle_activation_range: float | None = None  # m, rows of points, segments, the ball; None: d
    ball_feedforward: bool = False  # the ball's measured velocity enters its rows (3.6)
    # model errors the NSB expert does not model (issue 14): off by default
    drift_speed: float = 0.0  # m/s, a current of this speed in a direction drawn per episode
    drift_period: float | None = None  # s, the current's direction turns once per period; None: fixed
    gain_spread: float = 0.0  # per-robot actuator gain drawn per episode in [1 - s, 1 + s]
    velocity_lag: float = 0.0  # s, first-order lag of the robots' body velocities; 0: none
    # the NSB expert's speed saturation (issue 16): "robot", each robot's velocity norm-saturated
    # on its own (the default); "uniform", one factor for every robot of the env (the largest
    # overshoot's), so every direction and the ratios between robots, hence the barycenter
    # velocity's direction, are kept
    expert_saturation: str = "robot"
    # contact model (issue 24, nsb_gym.envs.core.world): "soft", the drive's velocities imposed on
    # the bodies (a robot driven into another or a wall sinks into it, contacts act only through
    # the position correction); "solid", each robot and ball a dynamic body pulled by its drive
    # within the Khepera's traction bound (world.DRIVE_FORCE): robots and walls
    # hold, a robot pushes what it drives into
    contacts: str = "soft"
    # the stall supervisor (issue 24, our extension of 4.1.7; nsb_gym.envs.core.supervisor):
    # "none", the thesis (a robot the obstacle function stops waits); "tangent", after
    # stall_window s in which the mission's progress (its errors below the obstacle level, in
    # units of their scales) did not drop by the fraction stall_progress while above
    # stall_tolerance, the robots near their closest obstacle turn about it for escape_time s
    stall_escape: str = "none"
    stall_window: float = 4.0  # s without progress that make a stall
    stall_progress: float = 0.05  # relative drop of the best progress that counts as progress
    stall_tolerance: float = 0.3  # progress (error-scale units) below which nothing stalls
    escape_time: float = 2.0  # s, one escape
    escape_speed: float | None = None  # m/s along the tangent; None: max_speed / 2
    escape_range: float = 1.25  # robots within this many activation ranges of their obstacle turn
    # the arena's walls as segment obstacles of the obstacle levels (ours; the thesis' robots
    # meet no wall): False, the walls only stop the robots physically
    wall_obstacles: bool = False

    #: variant names of the mission (first is the default)
    VARIANTS: ClassVar[tuple[str, ...]] = ("default",)
    #: the mission's length fields (m) that must fit in the arena (checked in __post_init__)
    ARENA_LENGTHS: ClassVar[tuple[str, ...]] = ()

    #: the check of every field (:func:`~nsb_gym.envs.core.fields.validate_fields`); mission
    #: configs add their own fields' rules
    RULES = dict(
        # the embodiments' own fields (speed limits, radius, ...): every one ``drive`` can name
        **{k: r for e in EMBODIMENTS.values() for k, r in e.RULES.items()},
        n_robots=integer(1), variant=text(), duration=positive(), dt=positive(),
        n_substeps=integer(1), arena=box(), drive=text(),
        position_noise=real(0.0), heading_noise=real(0.0),
        command_period=optional(positive()), packet_loss=real(0.0, 1.0, hi_open=True),
        command_delay=integer(0), expert_in_obs=boolean(),
        # the observation's optional blocks: a few dozen entries is what a policy uses; a typo
        # (10**6) would make a multi-million-entry observation
        obs_history=integer(0, MAX_OBS_HISTORY), n_neighbours=integer(0, MAX_LISTED),
        n_obstacles=integer(0, MAX_LISTED), contact_penalty=real(0.0), remove_failed=boolean(),
        agent_reward=boolean(),
        reward_weights=rule("None or a dict task name -> finite weight",
                            lambda v: v is None or (isinstance(v, dict) and all(
                                isinstance(k, str) and isinstance(w, numbers.Real)
                                and not isinstance(w, bool) and math.isfinite(w)
                                for k, w in v.items()))),
        obstacle_levels=integer(1), braking=boolean(), activation_range=optional(positive()),
        obstacle_activation_range=optional(positive()), ball_feedforward=boolean(),
        drift_speed=real(0.0), drift_period=optional(positive()),
        gain_spread=real(0.0, 1.0, hi_open=True), velocity_lag=real(0.0),
        expert_saturation=choice(*EXPERT_SATURATIONS), contacts=choice(*CONTACTS),
        stall_escape=choice(*STALL_ESCAPES), stall_window=positive(),
        stall_progress=real(0.0, 1.0, hi_open=True), stall_tolerance=real(0.0),
        escape_time=positive(), escape_speed=optional(positive()), escape_range=real(1.0),
        wall_obstacles=boolean(),
    )

    def __post_init__(self):
        if not self.variant:
            object.__setattr__(self, "variant", self.VARIANTS[0])
        validate_fields(self)  # types and ranges of every field, then the relations below
        if self.variant not in self.VARIANTS:
            raise ValueError(f"variant: unknown variant {self.variant!r} for {type(self).__name__}; "
                             f"expected one of {self.VARIANTS}")
        _check(isinstance(self.n_robots, (int, np.integer)) and self.n_robots >= self.min_robots,
               f"n_robots: expected an integer >= {self.min_robots}, got {self.n_robots!r}")
        for name in ("duration", "dt"):
            v = getattr(self, name)
            _check(np.isfinite(v) and v > 0, f"{name}: must be finite and > 0, got {v!r}")
        _check(self.n_substeps >= 1, f"n_substeps: must be >= 1, got {self.n_substeps}")
        # the embodiments whose own fields this config has (a ground mission has no vessel)
        drives = sorted(k for k, e in EMBODIMENTS.items() if all(hasattr(self, f) for f in e.RULES))
        _check(self.drive in drives, f"drive: expected one of {drives}, got {self.drive!r}")
        _check(self.position_noise >= 0 and self.heading_noise >= 0, "position_noise/heading_noise: must be >= 0")
        _check(self.command_period is None or self.command_period > 0, "command_period: must be > 0 or None")
        _check(0 <= self.packet_loss < 1, f"packet_loss: must be in [0, 1), got {self.packet_loss}")
        _check(self.command_delay >= 0, f"command_delay: must be >= 0, got {self.command_delay}")
        _check(self.n_neighbours >= 0 and self.n_obstacles >= 0, "n_neighbours/n_obstacles: must be >= 0")
        _check(isinstance(self.obstacle_levels, (int, np.integer))
               and not isinstance(self.obstacle_levels, bool) and self.obstacle_levels >= 1,
               f"obstacle_levels: expected an integer >= 1, got {self.obstacle_levels!r}")
        for name in ("activation_range", "obstacle_activation_range"):
            v = getattr(self, name)
            _check(v is None or (np.isfinite(v) and v > 0),
                   f"{name}: must be None or finite and > 0 m, got {v!r}")
        a = self.arena
        _check(len(a) == 4 and a[0] < a[2] and a[1] < a[3], f"arena: expected (xmin, ymin, xmax, ymax), got {a}")
        _check(self.drive != "vessel" or (self.drift_speed == 0 and self.gain_spread == 0
                                          and self.velocity_lag == 0),
               "drift_speed/gain_spread/velocity_lag: the vessel has its own current and "
               "thrusters (current, current_variation, actuator_lag); use those")
        _check(self.drive != "vessel" or self.contacts == "soft",
               "contacts: the vessels integrate their own model (2.14), their contacts are soft")
        # magnitudes that only a typo gives (finite, but overflowing the observations or hanging
        # an integrator): bounded by the episode and the arena
        for name in ("dt", "command_period", "maneuver_period"):
            v = getattr(self, name, None)
            _check(v is None or v <= self.duration,
                   f"{name}: {v!r} s exceeds the episode's duration ({self.duration} s)")
        extent = max(a[2] - a[0], a[3] - a[1])
        for name in ("position_noise",) + type(self).ARENA_LENGTHS:
            v = getattr(self, name)
            _check(v <= extent, f"{name}: {v!r} m exceeds the arena's extent ({extent:g} m)")
        _check(self.heading_noise <= np.pi,
               f"heading_noise: {self.heading_noise!r} rad exceeds pi")
        _check(self.drift_speed <= 10 * self.max_speed,
               f"drift_speed: {self.drift_speed!r} m/s exceeds 10 x max_speed ({self.max_speed})")

    min_robots = 2

    @property
    def dt_physics(self) -> float:
        """Physics step, s."""
        return self.dt / self.n_substeps

    @property
    def max_steps(self) -> int:
        """Control steps before truncation."""
        return int(round(self.duration / self.dt))


def _check(cond, msg):
    if not cond:
        raise ValueError(msg)


def config_from_kwargs(cls, kwargs: dict, defaults_by_variant: dict | None = None):
    """Build ``cls`` from constructor kwargs: unknown keys raise ``ValueError``; the variant's own
    defaults (``defaults_by_variant[variant]``) apply to keys the caller did not give."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(kwargs) - names, key=str)
    if unknown:
        import difflib

        close = {u: difflib.get_close_matches(str(u), sorted(names), n=1) for u in unknown}
        hint = "; ".join(f"{u!r}: did you mean {m[0]!r}?" for u, m in close.items() if m)
        raise ValueError(f"unknown option(s) {unknown} for {cls.__name__}"
                         + (f" ({hint})" if hint else "") + f"; valid options: {sorted(names)}")
    variant = kwargs.get("variant")
    if variant is not None and not isinstance(variant, str):
        raise ValueError(f"variant: expected a variant name (one of {cls.VARIANTS}) or None, "
                         f"got {variant!r}")
    variant = variant or cls.VARIANTS[0]
    merged = {}
    if variant == "hard":
        merged.update(REALISM_HARD)
    if defaults_by_variant and variant in defaults_by_variant:
        merged.update(defaults_by_variant[variant])
    merged.update(kwargs)
    merged["variant"] = variant
    return cls(**merged)
