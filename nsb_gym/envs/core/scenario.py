"""The small hook surface a mission implements; the simulation core owns the loop.

A mission is a :class:`Scenario` subclass plus a frozen config dataclass. Hooks:

* ``build(world, rng)``: add the mission's obstacles and ball to a fresh world, return the initial
  robot positions (n, 2) m and headings (n,) rad;
* ``events(sim)``: the mission schedule at ``sim.time`` (robot loss, pushes, formation switches);
* ``stack(snap)``: the NSB task stack for the current state, highest priority first, with the
  supervisor's choices (obstacle task only near an obstacle, closest first);
* ``errors(snap)``: task errors by priority, as named scalars (the same names every step);
* ``agent_features(snap)``: per-agent mission errors, (n_alive, k);
* ``reward(metrics)`` and ``success(metrics)``: read the once-per-step :class:`StepMetrics`.

The core derives the spaces, steps physics, computes the shared metrics once, builds observations
and info, and renders.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .config import GroundConfig

__all__ = ["Scenario", "Snapshot", "StepMetrics"]


@dataclass(frozen=True)
class Snapshot:
    """Typed state the controllers see (measured, i.e. with noise if enabled).

    Attributes:
        time: simulated time, s.
        positions: (n_alive, 2) measured positions of the live robots, m.
        headings: (n_alive,) measured headings, rad.
        velocities: (n_alive, 2) velocities, m/s.
        alive: (n_robots,) bool, which robots are in the arena.
        ball: (2,) ball position m, or None.
        ball_velocity: (2,) m/s, or None.
    """

    time: float
    positions: np.ndarray
    headings: np.ndarray
    velocities: np.ndarray
    alive: np.ndarray
    ball: np.ndarray | None
    ball_velocity: np.ndarray | None


@dataclass(frozen=True)
class StepMetrics:
    """Per-step metrics, computed once after physics and read by reward, termination and info.

    Attributes:
        time: s.
        errors: task error norms by priority, name -> float (units of each task), of the *true*
            state (without measurement noise; the controllers see the measured one).
        new_contacts: contacts begun during this step.
        collisions: cumulative contacts (robot-robot, robot-obstacle, robot-ball, robot-wall).
        min_separation: smallest surface-to-surface gap between two robots or a robot and an
            obstacle or the ball, m (negative while overlapping; walls excluded).
        success: whether the mission's goal state holds.
    """

    time: float
    errors: dict
    new_contacts: int
    collisions: int
    min_separation: float
    success: bool


def merge_reward_weights(self) -> None:
    """``reward_weights`` of the config over the mission's (unknown task names: an error); the
    ``__init__`` step of :class:`Scenario` and of the batched scenario alike."""
    extra = getattr(self.cfg, "reward_weights", None)
    if not extra:
        return
    known = set(type(self).reward_weights) | set(type(self).error_scales)
    bad = sorted(set(extra) - known)
    if bad:
        raise ValueError(f"reward_weights: unknown task(s) {bad}; this mission's are "
                         f"{sorted(known)}")
    self.reward_weights = {**type(self).reward_weights, **{k: float(w) for k, w in extra.items()}}


def per_snapshot(self, snap, compute, *state):
    """``compute(snap)``, evaluated once per snapshot and value of ``state`` (the mission state
    it also reads, e.g. the swap count). The hooks of one step share it: the measured and the
    true snapshot (the same object without noise) are both kept in ``self._memo``. The value is
    shared, so callers must not modify it. (The method of both scenario bases.)"""
    for s, cache in self._memo:
        if s is snap:
            break
    else:
        cache = {}
        self._memo = [(snap, cache)] + self._memo[:1]
    key = (compute.__name__, state)
    if key not in cache:
        cache[key] = compute(snap)
    return cache[key]


class Scenario(ABC):
    """Base class of a mission; see the module docstring for the hooks."""

    #: mission name, also the module name ``nsb_gym.envs.<name>_v0``
    name = "scenario"
    #: the mission's frozen config dataclass
    config_cls: type[GroundConfig] | None = None
    #: per-variant defaults applied before user kwargs
    variant_defaults: dict = {}

    def __init__(self, cfg):
        self.cfg = cfg
        self._memo = []  # [(snapshot, {key: value})] of the two latest snapshots
        self._merge_reward_weights()

    _merge_reward_weights = merge_reward_weights

    per_snapshot = per_snapshot

    # hooks ---------------------------------------------------------------------------------
    @abstractmethod
    def build(self, world, rng):
        """Mission hook (see the module docstring)."""

    def events(self, sim) -> None:
        """Mission schedule; default: none."""

    @abstractmethod
    def stack(self, snap: Snapshot) -> list:
        """Mission hook (see the module docstring)."""

    @abstractmethod
    def errors(self, snap: Snapshot) -> dict:
        """Mission hook (see the module docstring)."""

    @abstractmethod
    def agent_features(self, snap: Snapshot) -> np.ndarray:
        """Mission hook (see the module docstring)."""

    #: number of per-agent mission features
    n_features = 0
    #: (name, width) of the ``n_features`` agent features, in order (``env.obs_slices``)
    feature_names: tuple = ()

    def reward(self, m: StepMetrics) -> float:
        """Default shaping: priority-weighted task errors and a contact penalty.

        ``r = -sum_k w_k e_k / s_k - contact_penalty * new_contacts`` with the weights
        ``reward_weights`` (higher priority, larger weight) and scales ``error_scales``.
        """
        r = 0.0
        for (name, e) in m.errors.items():
            r -= self.reward_weights.get(name, 0.0) * e / self.error_scales.get(name, 1.0)
        return float(r - self.cfg.contact_penalty * m.new_contacts)

    reward_weights: dict = {}
    error_scales: dict = {}

    def agent_errors(self, snap):
        """Mission hook: each live agent's own share of the per-agent tasks, a dict task ->
        (n_alive,) on the scale of the team error; default None (no per-agent task)."""
        return None

    def agent_rewards(self, m: StepMetrics, snap, team: float):
        """Per-agent rewards (n_alive,) with ``agent_reward``, else None: the ``team`` reward
        with each per-agent task's team error replaced by the agent's own (the batched
        :meth:`~nsb_gym.envs.core.batch_scenario.BatchScenario.agent_rewards` rule)."""
        if not getattr(self.cfg, "agent_reward", False):
            return None
        n = snap.positions.shape[0]
        r = np.full(n, float(team))
        for name, e in (self.agent_errors(snap) or {}).items():
            w = self.reward_weights.get(name, 0.0) / self.error_scales.get(name, 1.0)
            r += w * (m.errors[name] - np.asarray(e))
        return r

    @abstractmethod
    def success(self, m: StepMetrics) -> bool:
        """Mission hook (see the module docstring)."""

    def arena(self):
        """Walls (xmin, ymin, xmax, ymax) m; default: the config's ``arena``."""
        return self.cfg.arena

    def returns(self) -> dict:
        """How many times each robot slot can come back after a loss in one episode, {slot:
        count} (PettingZoo's ``remove_failed`` names each return as a new agent); default none."""
        return {}

    def draw_extras(self) -> dict:
        """Geometry for the renderer: {'target': (2,), 'slots': (n, 2), 'circle': (c, r)}."""
        return {}
