"""Embodiments: what a robot is, behind one interface the batched simulation loop drives.

An embodiment owns how an action becomes motion: the command it latches when a command packet
reaches the robot, the body velocities of every physics sub-step that follow from it, its
saturations, its own-state observation block (:meth:`Embodiment.observe_self`) and its render
glyph. The loop (:mod:`nsb_gym.envs.core.batch_sim`)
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
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from ...controllers.unicycle import point_offset_control, quantize, saturate_unicycle
from .fields import boolean, positive

__all__ = ["Embodiment", "Khepera", "HolonomicDisc", "EMBODIMENTS", "make_embodiment"]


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

    # actions ------------------------------------------------------------------------------
    #: entries of one robot's action (a planar velocity reference: 2)
    action_dim = 2

    def command(self, actions: np.ndarray) -> np.ndarray:
        """The commands (B, n, action_dim) that the validated actions (B, n, action_dim) in
        [-1, 1] ask for. Default: a planar velocity reference, the action clipped to [-1, 1],
        scaled by ``max_speed`` and norm-saturated at ``max_speed`` (m/s)."""
        from .batch_sim import _saturate_rows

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
        # heading at each sub-step: theta_{s+1} = theta_s + dt omega_s (a sequential sum)
        theta = np.empty(omega.shape)
        theta[0] = heading
        np.multiply(dt, omega[:-1], out=theta[1:])
        np.add.accumulate(theta, axis=0, out=theta)
        mid = theta + 0.5 * dt * omega
        vel = np.empty(omega.shape + (2,))
        np.multiply(speed, np.cos(mid), out=vel[..., 0])
        np.multiply(speed, np.sin(mid), out=vel[..., 1])
        return vel, omega


#: the config's ``drive`` value -> embodiment class
EMBODIMENTS = {cls.name: cls for cls in (Khepera, HolonomicDisc)}


def make_embodiment(cfg, n_envs: int, n: int) -> Embodiment:
    """The embodiment the config's ``drive`` names, for ``n_envs`` environments of ``n`` robots."""
    try:
        cls = EMBODIMENTS[cfg.drive]
    except KeyError:
        raise ValueError(f"drive: unknown embodiment {cfg.drive!r}; expected one of "
                         f"{sorted(EMBODIMENTS)}") from None
    return cls(cfg, n_envs, n)
