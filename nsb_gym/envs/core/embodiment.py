"""Embodiments: what a robot is, behind one interface the batched simulation loop drives.

An embodiment owns how an action becomes motion: the command it latches when a command packet
reaches the robot, the body velocities of every physics sub-step that follow from it, its
saturations, its own-state observation block (:meth:`Embodiment.observe_self`) and its render
glyph. The loop (:mod:`nsb_gym.envs.core.sim`)
does not know which one it drives: it hands the embodiment the batch's planar references and the
command schedule, and writes the velocities the embodiment returns into the physics world
(velocity-imposing bodies: Pymunk resolves the contacts, it does not integrate the robot's own
dynamics). A force-driven body fits the same interface: its ``substeps`` integrates its own
model (with its own stated scheme) over the sub-steps and returns the resulting velocities.

Shapes: B environments, n robot slots; every array has a leading (B, n). Commands of lost robots
are zeroed by :meth:`Embodiment.clear`.

* :class:`Khepera`: the Khepera II unicycle of 4.4.1 behind the point-offset heading controller
  (:func:`~nsb_gym.controllers.unicycle.point_offset_control`), saturated at 0.40 m/s and
  180 deg/s, optionally with the encoder quantization (0.8 cm/s, 9 deg/s); the heading is
  integrated in closed form over the sub-steps (mid-point velocity direction).
* :class:`HolonomicDisc`: a disc that takes the planar reference as its velocity.
* :class:`Vessel`: the marine surface vessel of 5.1, force-driven (its own 3-DOF model).
* :class:`Antenna`: the mobile radio antenna of 5.2 (a holonomic point with a radio).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ...controllers.unicycle import point_offset_control, quantize, saturate_unicycle
from .fields import boolean, choice, nonempty_tuple, optional, positive, real

__all__ = ["Embodiment", "Khepera", "HolonomicDisc", "Vessel", "Antenna", "EMBODIMENTS",
           "make_embodiment", "antenna_radio"]


class Embodiment(ABC):
    """Base class of a robot embodiment (see the module docstring).

    Args:
        cfg: the mission config (the embodiment reads its own fields from it).
        n_envs: B.
        n: robot slots per environment.
    """

    #: name used by the config's ``drive`` field
    name = ""
    #: glyph the renderer draws ("unicycle": a disc with a heading tick, "disc")
    glyph = "disc"
    #: the config fields the embodiment reads, with their rules
    #: (:mod:`nsb_gym.envs.core.fields`): the config's checks include them
    RULES: dict = dict(max_speed=positive(), robot_radius=positive())

    def __init__(self, cfg, n_envs: int, n: int):
        self.cfg = cfg
        self.B, self.n = int(n_envs), int(n)
        self.max_speed = float(cfg.max_speed)

    @property
    def speed_limit(self):
        """The planar speed limit m/s of the expert's velocities: a scalar, or one per slot (n,)
        (an embodiment whose slots differ); default ``max_speed``."""
        return self.max_speed

    # actions ------------------------------------------------------------------------------
    #: entries of one robot's action (a planar velocity reference: 2)
    action_dim = 2

    @classmethod
    def action_dim_of(cls, cfg) -> int:
        """The action entries per robot that config ``cfg`` gives (before an instance exists)."""
        return cls.action_dim

    def command(self, actions: np.ndarray) -> np.ndarray:
        """The commands (B, n, action_dim) that the validated actions (B, n, action_dim) in
        [-1, 1] ask for. Default: a planar velocity reference, the action clipped to [-1, 1],
        scaled by ``max_speed`` and norm-saturated at ``max_speed`` (m/s)."""
        from .sim import _saturate_rows

        return _saturate_rows(np.minimum(np.maximum(actions, -1.0), 1.0) * self.max_speed,
                              self.max_speed)

    def expert_action(self, velocities: np.ndarray) -> np.ndarray:
        """The action (B, n, action_dim) in [-1, 1] of the NSB expert's planar velocities (B, n,
        2) m/s (already saturated at ``max_speed``). Default: ``velocities / max_speed``."""
        return velocities / self.max_speed

    def info(self) -> dict:
        """Embodiment state the envs add to ``info`` (name -> (B, ...) array); default none."""
        return {}

    # command state ------------------------------------------------------------------------
    @abstractmethod
    def commands(self) -> tuple:
        """A copy of the commands currently applied, a tuple of (B, n, ...) arrays."""

    @abstractmethod
    def latch(self, u: np.ndarray, heading: np.ndarray, envs: np.ndarray) -> None:
        """A new command reaches the robots of the environments ``envs`` (B,) bool: the planar
        references ``u`` (B, n, 2) m/s, with the measured headings ``heading`` (B, n) rad held
        over the period."""

    @abstractmethod
    def clear(self, mask: np.ndarray) -> None:
        """Zero the commands of the robots ``mask`` (B, n) bool (lost, or a fresh episode)."""

    # motion -------------------------------------------------------------------------------
    @abstractmethod
    def substeps(self, old: tuple, first: np.ndarray, heading: np.ndarray, dt: float, k: int):
        """Body velocities of ``k`` physics sub-steps of ``dt`` s: sub-steps before ``first``
        (B,) of env b run the commands ``old`` (from :meth:`commands` before the latch), the
        others the current ones. ``heading`` (B, n) is the true heading at the first sub-step.

        Returns (velocities (k, B, n, 2) m/s, angular rates (k, B, n) rad/s)."""

    #: entries of the own-state observation block (:meth:`observe_self`)
    own_size = 6
    #: (name, width) of the own-state block, in order (``obs_slices``)
    own_names: tuple = (("position", 2), ("heading_cos_sin", 2), ("velocity", 2))

    def observe_self(self, snap) -> np.ndarray:
        """The own-state observation block (B, n, own_size) of the measured snapshot: position
        x, y (m), cos and sin of the heading, velocity (m/s) (observation entries 0-5)."""
        B, n = snap.alive.shape
        out = np.empty((B, n, 6))
        out[..., 0:2] = snap.positions
        out[..., 2] = np.cos(snap.headings)
        out[..., 3] = np.sin(snap.headings)
        out[..., 4:6] = snap.velocities
        return out

    @staticmethod
    def _split(k, first, old, cur):
        """Per sub-step choice between ``old`` and ``cur`` (B, n, ...): (k, B, n, ...)."""
        new = (np.arange(k)[:, None] >= first[None, :])  # (k, B)
        shape = new.shape + (1,) * (cur.ndim - 1)
        return np.where(new.reshape(shape), cur[None], old[None])


class HolonomicDisc(Embodiment):
    """A holonomic disc: the planar reference is its velocity (no heading dynamics)."""

    name = "holonomic"
    glyph = "disc"

    def __init__(self, cfg, n_envs, n):
        super().__init__(cfg, n_envs, n)
        self.cmd_u = np.zeros((self.B, self.n, 2))

    def commands(self):
        return (self.cmd_u.copy(),)

    def latch(self, u, heading, envs):
        self.cmd_u[envs] = u[envs]

    def clear(self, mask):
        self.cmd_u[mask] = 0.0

    def substeps(self, old, first, heading, dt, k):
        vel = self._split(k, first, old[0], self.cmd_u)
        return vel, np.zeros(vel.shape[:-1])


class Khepera(Embodiment):
    """Khepera II unicycle behind the point-offset heading controller (4.4.1); see the module
    docstring. Reads ``max_speed``, ``max_turn_rate``, ``heading_offset`` and
    ``wheel_quantization`` from the config."""

    name = "unicycle"
    glyph = "unicycle"
    RULES = dict(Embodiment.RULES, max_turn_rate=positive(), heading_offset=positive(),
                 wheel_quantization=boolean())
    speed_quantum = 0.008  # m/s
    turn_quantum = float(np.deg2rad(9.0))  # rad/s

    def __init__(self, cfg, n_envs, n):
        super().__init__(cfg, n_envs, n)
        self.cmd_v = np.zeros((self.B, self.n))
        self.cmd_w = np.zeros((self.B, self.n))

    def commands(self):
        return self.cmd_v.copy(), self.cmd_w.copy()

    def latch(self, u, heading, envs):
        cfg = self.cfg
        v, w = point_offset_control(u[envs], heading[envs], cfg.heading_offset)
        v, w = saturate_unicycle(v, w, cfg.max_speed, cfg.max_turn_rate)
        if cfg.wheel_quantization:
            v, w = quantize(v, self.speed_quantum), quantize(w, self.turn_quantum)
        self.cmd_v[envs] = v
        self.cmd_w[envs] = w

    def clear(self, mask):
        self.cmd_v[mask] = 0.0
        self.cmd_w[mask] = 0.0

    def substeps(self, old, first, heading, dt, k):
        speed = self._split(k, first, old[0], self.cmd_v)
        omega = self._split(k, first, old[1], self.cmd_w)
        # heading at each sub-step: theta_{s+1} = theta_s + dt omega_s (a sequential sum, one
        # contiguous (B, n) add per sub-step: np.add.accumulate's arithmetic, without its
        # strided walk along the first axis)
        theta = np.empty(omega.shape)
        theta[0] = heading
        np.multiply(dt, omega[:-1], out=theta[1:])
        for s in range(1, k):
            np.add(theta[s - 1], theta[s], out=theta[s])
        mid = theta + 0.5 * dt * omega
        vel = np.empty(omega.shape + (2,))
        np.multiply(speed, np.cos(mid), out=vel[..., 0])
        np.multiply(speed, np.sin(mid), out=vel[..., 1])
        return vel, omega


def _triple(rule):
    from .fields import _tuple_of
    from .fields import rule as make_rule

    return make_rule(f"a tuple of 3 ({rule.doc})",
                     lambda v: (t := _tuple_of(v, 3)) is not None and all(rule(x) is None for x in t))


class Vessel(Embodiment):
    """A marine surface vessel (thesis 2.2, 5.1): the 3-DOF model (2.14) with the thesis' M and N
    (5.9-5.10), its thrusters (Fig. 5.3) and its adaptive backstepping maneuvering controller
    (5.1.3, :class:`~nsb_gym.controllers.vessel.BacksteppingController`).

    Pymunk cannot hold M's off-diagonal added mass, so the vessel integrates its own model:
    classical RK4 (:func:`~nsb_gym.controllers.vessel.rk4_step`) at every physics sub-step, the
    forces held over it. Per sub-step it hands the world the velocities that move each body by
    exactly the model's displacement, ``(eta_{s+1} - eta_s) / dt``, so the Pymunk bodies carry
    the model's trajectory (contacts are detected, and a contact shifts the body, not the
    model's velocity). The body velocities nu = [u, v, r] are the vessel's own state.

    Actions (``action``):

    * ``"velocity"`` (default): a planar NED velocity reference, ``max_speed`` m/s at norm 1
      (the NSB supervisor's output, 5.1.1); the maneuvering controller turns it into forces
      every ``maneuver_period`` s (default: every sub-step), saturated (:func:`saturate_tau`);
    * ``"force"``: tau itself, 3 per vessel in [-1, 1] times (7.0e5 N, 3.5e4 N, 3.5e6 N m),
      saturated the same way (no sway force above 2 m/s). The maneuvering controller still runs
      in the background on the NSB expert's velocities: its forces are the expert action and its
      estimate the reported current.

    Environment and realism: the current ``current`` (3,) N in NED (the thesis'
    [-1e4, -3e4, 0]); ``current_variation`` scales its magnitude by 1 + a sin(2 pi t / period)
    (``current_period``); ``actuator_lag`` a first-order lag (s) on the applied forces.
    ``vessel_model`` "linear" (the thesis' N) or "nonlinear" (Coriolis (2.16), D = N).

    Own observation block (9 entries): x, y (m, NED), cos and sin of the heading, the NED
    velocity (m/s) and the body velocities u, v (m/s), r (rad/s).
    """

    name = "vessel"
    glyph = "hull"
    own_size = 9
    own_names: tuple = (("position", 2), ("heading_cos_sin", 2), ("velocity", 2),
                        ("body_velocity", 3))

    @classmethod
    def action_dim_of(cls, cfg) -> int:
        """3 (surge, sway, yaw forces) with ``action="force"``, else 2 (a planar velocity)."""
        return 3 if getattr(cfg, "action", "velocity") == "force" else 2
    RULES = dict(Embodiment.RULES, vessel_model=choice("linear", "nonlinear"),
                 actuation=choice("auto", "full", "under"), action=choice("velocity", "force"),
                 current=_triple(real()), current_variation=real(0.0, 1.0),
                 current_period=positive(), actuator_lag=real(0.0),
                 maneuver_period=optional(positive()), heading_gain=positive(),
                 velocity_gains=_triple(positive()), adaptation_gains=_triple(positive()),
                 reference_filter=positive(), turn_slowdown=boolean(), astern=boolean(),
                 slowdown_power=positive(), hold_station=boolean())

    def __init__(self, cfg, n_envs, n):
        super().__init__(cfg, n_envs, n)
        from ...controllers.vessel import (
            TAU_MAX,
            THESIS_M,
            THESIS_N,
            BacksteppingController,
            VesselModel,
        )

        self.model = VesselModel(THESIS_M, THESIS_N, nonlinear=cfg.vessel_model == "nonlinear")
        self.ctrl = BacksteppingController(
            self.model, (self.B, self.n), k1=cfg.heading_gain, K2=cfg.velocity_gains,
            Gamma=cfg.adaptation_gains, actuation=cfg.actuation,
            filter_time_constant=cfg.reference_filter, hold_station=cfg.hold_station)
        self.force = cfg.action == "force"
        self.action_dim = self.action_dim_of(cfg)
        self.tau_max = np.asarray(TAU_MAX, float)
        mp = cfg.maneuver_period
        self.every = 1 if mp is None else max(1, int(round(mp / cfg.dt_physics)))
        self.current = np.asarray(cfg.current, float)
        self.nu = np.zeros((self.B, self.n, 3))
        self.tau = np.zeros((self.B, self.n, 3))  # applied (after the lag)
        self.tau_ctrl = np.zeros((self.B, self.n, 3))  # the controller's last (saturated) output
        self.cmd = np.zeros((self.B, self.n, self.action_dim))  # the latched command
        self._new = np.zeros((self.B, self.n, self.action_dim))  # latched, applied at `first`
        self._astern = np.zeros((self.B, self.n), dtype=bool)  # vessels going astern
        self.times = None  # (B, k) sub-step times, set by the sim before substeps()
        self.expert_velocity = None  # (B, n, 2): the NSB expert's, set by the sim ("force")

    @property
    def needs_expert(self) -> bool:
        """Whether the sim must hand over the expert's velocities every step ("force")."""
        return self.force

    def command(self, actions):
        if not self.force:
            return super().command(actions)
        return np.minimum(np.maximum(actions, -1.0), 1.0) * self.tau_max

    def expert_action(self, velocities):
        if not self.force:
            return super().expert_action(velocities)
        return self.tau_ctrl / self.tau_max

    def commands(self):
        return (self.cmd.copy(),)

    def latch(self, u, heading, envs):
        self._new[envs] = u[envs]

    def clear(self, mask):
        self.cmd[mask] = 0.0
        self._new[mask] = 0.0
        self.nu[mask] = 0.0
        self.tau[mask] = 0.0
        self.tau_ctrl[mask] = 0.0
        self._astern[mask] = False
        self.ctrl.reset(mask)

    def hold(self, mask):
        """The end-of-mission rule (5.1.5) for the vessels ``mask`` (B, n)."""
        self.ctrl.hold(np.asarray(mask, dtype=bool))

    def _current(self, t):
        """The current (B, 3) N at the envs' times ``t`` (B,)."""
        cfg = self.cfg
        if cfg.current_variation == 0.0:
            return np.broadcast_to(self.current, (t.shape[0], 3))
        scale = 1.0 + cfg.current_variation * np.sin(2.0 * np.pi * t / cfg.current_period)
        return scale[:, None] * self.current

    def _reference(self, velocity, heading):
        # beta None: the controller takes 0 while fully actuated and its low-passed measured
        # sideslip while underactuated (BacksteppingController.set_reference)
        reverse = None
        if self.cfg.astern:
            # go astern when the course is far behind a slow vessel (ours: turning on the spot
            # drifts it sideways, the sway coupling beats the tunnel thruster); back ahead once
            # the course is within 60 deg of the bow
            chi = np.arctan2(velocity[..., 1], velocity[..., 0])
            err = np.abs((chi - heading + np.pi) % (2 * np.pi) - np.pi)
            slow = np.abs(self.nu[..., 0]) < 0.5
            self._astern = np.where(self._astern, err > np.deg2rad(60.0),
                                    slow & (err > np.deg2rad(120.0)))
            reverse = self._astern
            heading = np.where(reverse, heading + np.pi, heading)  # the stern leads
            U = np.hypot(velocity[..., 0], velocity[..., 1])
            cap = np.where(reverse, np.minimum(1.0, 1.0 / np.maximum(U, 1e-12)), 1.0)
            velocity = velocity * cap[..., None]  # astern at 1 m/s at most
        if self.cfg.turn_slowdown:
            # the speed along the current heading: a vessel that must turn first does not run
            # off at full speed the wrong way (kept above 0.06 m/s so the course still counts)
            U = np.hypot(velocity[..., 0], velocity[..., 1])
            c = (velocity[..., 0] * np.cos(heading) + velocity[..., 1] * np.sin(heading)) / \
                np.maximum(U, 1e-12)
            f = np.maximum(np.maximum(c, 0.0) ** float(self.cfg.slowdown_power),
                           np.minimum(1.0, 0.06 / np.maximum(U, 1e-12)))
            if self.ctrl.hold_station:  # a held vessel keeps station: not slowed by its turn
                f = np.where(self.ctrl._held, 1.0, f)
            velocity = velocity * f[..., None]
        self.ctrl.set_reference(velocity, None, reverse)

    def substeps(self, old, first, heading, dt, k):
        from ...controllers.vessel import rk4_step, saturate_tau

        cfg, B, n = self.cfg, self.B, self.n
        times = self.times if self.times is not None else np.zeros((B, k))
        eta = np.zeros((B, n, 3))
        eta[..., 2] = heading
        nu = self.nu
        vel = np.empty((k, B, n, 2))
        omega = np.empty((k, B, n))
        lag = cfg.actuator_lag
        keep = 0.0 if lag == 0 else float(np.exp(-dt / lag))
        if self.force and self.expert_velocity is not None:
            self._reference(self.expert_velocity, heading)
        for s in range(k):
            now = first == s
            if now.any():
                self.cmd[now] = self._new[now]
                if not self.force:
                    self._reference(self.cmd, eta[..., 2])
            if s % self.every == 0:
                tau = self.ctrl.control(eta, nu, self.every * dt)
                self.tau_ctrl = saturate_tau(tau, nu[..., 0])
            target = saturate_tau(self.cmd, nu[..., 0]) if self.force else self.tau_ctrl
            self.tau = target if keep == 0.0 else keep * self.tau + (1.0 - keep) * target
            w = np.broadcast_to(self._current(times[:, s])[:, None, :], nu.shape)
            eta1, nu = rk4_step(self.model, eta, nu, self.tau, w, dt)
            vel[s] = (eta1[..., :2] - eta[..., :2]) / dt
            omega[s] = (eta1[..., 2] - eta[..., 2]) / dt
            eta = eta1
        self.nu = nu
        return vel, omega

    def observe_self(self, snap):
        out = np.empty(snap.alive.shape + (9,))
        out[..., :6] = super().observe_self(snap)
        out[..., 6:9] = self.nu
        return out

    def info(self):
        """``current_estimates`` (B, n, 3) N per vessel and ``current_estimate`` (B, 3) N, their
        mean over the fleet (NED); ``body_velocities`` (B, n, 3); ``forces`` (B, n, 3) applied."""
        w = self.ctrl.w_hat
        return {"current_estimates": w, "current_estimate": w.mean(axis=1),
                "body_velocities": self.nu.copy(), "forces": self.tau.copy()}


def antenna_radio(cfg, n: int):
    """The radio of ``n`` MANET slots: power levels, r_max and d_max, each (n,).

    The ``cfg.n_robots`` antennas come first, then the robot. r_max is (5.11)
    (:func:`~nsb_gym.controllers.manet.transmission_range`), d_max = (1 - comfort_margin) r_max
    (5.12).
    """
    from ...controllers.manet import transmission_range

    m = int(cfg.n_robots)
    power = np.full(n, float(cfg.power))
    if cfg.antenna_power is not None:
        if len(cfg.antenna_power) != m:
            raise ValueError(f"antenna_power: expected {m} powers (one per antenna), got "
                             f"{len(cfg.antenna_power)}")
        power[:m] = np.asarray(cfg.antenna_power, float)
    r_max = transmission_range(power, r_ref=float(cfg.radio_range),
                               path_loss_exponent=float(cfg.path_loss))
    return power, r_max, (1.0 - float(cfg.comfort_margin)) * r_max


class Antenna(HolonomicDisc):
    """A mobile radio antenna (thesis 5.2): a holonomic point whose planar reference is its
    velocity, with a radio.

    Slots. The first ``cfg.n_robots`` slots are antennas (``max_speed``, the thesis' 1.5 m/s);
    the slots after them are the mobile robot the antennas cover (the thesis' *agent*, also a
    holonomic point, ``robot_speed``, 1 m/s), which carries the same radio.

    Radio (5.11-5.12, :mod:`nsb_gym.controllers.manet`): each node's transmission range
    ``r_max = radio_range (power / 1) ** (1 / path_loss)`` (:func:`transmission_range`), its
    comfort zone ``d_max = (1 - comfort_margin) r_max`` and ``d_min``; ``power`` is every node's
    power level, ``antenna_power`` (one per antenna) overrides it per antenna. The thesis: 24 m,
    16 m (margin 1/3) and 6 m at power 1. :attr:`r_max`, :attr:`d_max` and :attr:`d_min` are
    (n,) per slot; an antenna that fails keeps its radio unless it leaves (the mission decides).
    """

    name = "antenna"
    glyph = "disc"
    RULES = dict(Embodiment.RULES, robot_speed=positive(), radio_range=positive(),
                 power=positive(), path_loss=real(1.0), comfort_margin=real(0.0, 1.0, True, True),
                 d_min=positive(), antenna_power=optional(nonempty_tuple(positive())))

    def __init__(self, cfg, n_envs, n):
        super().__init__(cfg, n_envs, n)
        m = int(cfg.n_robots)
        self.n_antennas = m
        lim = np.full(self.n, float(cfg.max_speed))
        lim[m:] = float(cfg.robot_speed)
        self._limit = lim
        self.power, self.r_max, self.d_max = antenna_radio(cfg, self.n)
        self.d_min = np.full(self.n, float(cfg.d_min))
        if (self.d_min >= self.d_max).any():
            raise ValueError(
                f"radio_range: {cfg.radio_range:g} m gives d_max = (1 - comfort_margin) r_max = "
                f"{self.d_max.min():.3g} m at the lowest power, not above d_min = {cfg.d_min:g} m; "
                f"widen radio_range (or power), narrow comfort_margin, or lower d_min")
        #: (B, n) slots whose motors failed (:meth:`freeze`): they stay where they are
        self.frozen = np.zeros((self.B, self.n), dtype=bool)

    def freeze(self, mask) -> None:
        """The motors of the slots ``mask`` (B, n) fail: their commands are 0 until the episode
        ends (the radio keeps working)."""
        self.frozen |= mask
        self.cmd_u[mask] = 0.0

    def clear(self, mask):
        super().clear(mask)
        self.frozen[mask] = False

    @property
    def speed_limit(self):
        """(n,) m/s: ``max_speed`` for the antennas, ``robot_speed`` for the robot slots."""
        return self._limit

    def command(self, actions):
        """Planar velocity references: actions clipped to [-1, 1] times each slot's speed limit,
        norm-saturated at it (m/s); 0 for frozen slots."""
        from .sim import _saturate_rows

        lim = self._limit
        u = _saturate_rows(np.minimum(np.maximum(actions, -1.0), 1.0) * lim[:, None], lim)
        if self.frozen.any():
            u[self.frozen] = 0.0
        return u

    def expert_action(self, velocities):
        """``velocities / speed_limit`` per slot."""
        return velocities / self._limit[:, None]


#: the config's ``drive`` value -> embodiment class
EMBODIMENTS = {cls.name: cls for cls in (Khepera, HolonomicDisc, Vessel, Antenna)}


def make_embodiment(cfg, n_envs: int, n: int) -> Embodiment:
    """The embodiment the config's ``drive`` names, for ``n_envs`` environments of ``n`` robots."""
    try:
        cls = EMBODIMENTS[cfg.drive]
    except KeyError:
        raise ValueError(f"drive: unknown embodiment {cfg.drive!r}; expected one of "
                         f"{sorted(EMBODIMENTS)}") from None
    return cls(cfg, n_envs, n)
