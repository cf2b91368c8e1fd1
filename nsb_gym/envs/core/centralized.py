"""Gymnasium adapter: one centralized agent commands every robot of a mission.

* Action: ``Box(-1, 1, (2 n,), float32)``, robot i's planar velocity reference at ``[2i, 2i+1]``
  (world frame, scaled by ``max_speed``; each robot's norm saturated at ``max_speed``). Entries of
  lost robots are ignored.
* Observation: the per-agent observations of :mod:`nsb_gym.envs.core.observe` concatenated in
  robot order, ``(n * obs_dim,)`` float32.
* Reward, info, truncation: as the PettingZoo version (same simulation core).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .base import RENDER_MODES, MissionEnvCore
from .spec import CutoffSpec

__all__ = ["CentralizedEnv"]


class CentralizedEnv(CutoffSpec, MissionEnvCore, gym.Env):
    """Gymnasium environment of one NSB mission, all robots commanded by one policy."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, render_mode=None, **kwargs):
        self._init_core(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, render_fps=round(1.0 / self.config.dt))
        self.action_space = spaces.Box(-1.0, 1.0, (2 * self.n_robots,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim * self.n_robots,), np.float32)

    def reset(self, *, seed=None, options=None):
        """Rebuild the world; initial configuration drawn from ``seed``."""
        super().reset(seed=seed)
        self._record_reset([self.np_random], options)
        self.sim.reset(self.np_random)
        return self._obs_matrix().reshape(-1), self._info()

    def step(self, action):
        """Apply the stacked planar references of all robots. Stepping before :meth:`reset`, or
        after the episode was truncated, raises ``RuntimeError`` (call reset())."""
        self._check_started()
        if self.sim.truncated:
            raise RuntimeError(f"step() after the episode ended (truncated at duration = "
                               f"{self.config.duration} s): call reset()")
        a = self._check_action_matrix(action)
        metrics = self.sim.step(a)
        self._record_step(a)
        obs = self._obs_matrix().reshape(-1)
        reward = float(self.scenario.reward(metrics))
        if self.render_mode == "human":
            self.render()
        return obs, reward, False, bool(self.sim.truncated), self._info()

    def _replay(self, record) -> None:
        self._np_random = self._generator(record["rng"][0])
        self.reset(options=record["options"])
        for a in record["actions"]:
            self.step(a.reshape(-1))

    def expert_action(self, method: str = "nsb") -> np.ndarray:
        """Expert action (2 n,) float32 of ``method`` ("nsb", "layered", "motor_schema")."""
        self._check_started("expert_action()")
        return self.sim.expert_actions(method).reshape(-1).astype(np.float32)
