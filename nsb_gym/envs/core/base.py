"""Shared machinery of the two environment APIs: config, spaces, observations, info, rendering.

:class:`MissionEnvCore` is mixed into the PettingZoo and the Gymnasium adapters; it holds the
config, the scenario and the :class:`~nsb_gym.envs.core.sim.MissionSim`, and builds everything
both APIs return from the once-per-step :class:`~nsb_gym.envs.core.scenario.StepMetrics`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .config import config_from_kwargs
from .cost import step_costs
from .observe import build_observations, obs_size, obs_slices
from .replay import ReplayCopy
from .sim import MissionSim

__all__ = ["MissionEnvCore", "RENDER_MODES", "as_real_array"]

RENDER_MODES = ("human", "rgb_array")


def as_real_array(a, name) -> np.ndarray:
    """``a`` as a float64 array, refusing what NumPy would convert with a loss or an obscure
    error (complex numbers, strings, objects, None) with a ``ValueError`` naming ``name``."""
    if a is None:
        raise ValueError(f"{name}: expected real numbers, got None")
    arr = np.asarray(a)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype} ({a!r:.60})")
    return arr.astype(np.float64, copy=False)


class MissionEnvCore(ReplayCopy):
    """Config, simulation, observations, info and rendering shared by both adapters."""

    scenario_cls = None  # set by each mission's env classes

    def _init_core(self, render_mode, kwargs):
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {RENDER_MODES} or None, got {render_mode!r}")
        sc = self.scenario_cls
        self.config = config_from_kwargs(sc.config_cls, kwargs, sc.variant_defaults)
        self.scenario = sc(self.config)
        self.sim = MissionSim(self.scenario)
        self.render_mode = render_mode
        self._renderer = None
        self.n_robots = self.config.n_robots
        self.obs_dim = obs_size(self.config, self.scenario.n_features)
        self._np_random_core = None

    # copy / pickle: by replay of the episode (nsb_gym.envs.core.replay)
    def _init_kwargs(self) -> dict:
        return dict(dataclasses.asdict(self.config), render_mode=self.render_mode)

    # ------------------------------------------------------------------ typed state
    @property
    def positions(self) -> np.ndarray:
        """(n_active, 2) true positions of the robots in the arena, m."""
        return self.sim.true_positions.copy()

    @property
    def headings(self) -> np.ndarray:
        """(n_active,) true headings, rad."""
        return self.sim.true_headings.copy()

    @property
    def sim_time(self) -> float:
        """Simulated time, s."""
        return self.sim.time

    @property
    def alive(self) -> np.ndarray:
        """(n_robots,) bool, robots currently in the arena."""
        return self.sim.alive.copy()

    @property
    def target_position(self) -> np.ndarray:
        """(2,) position of the escorted target, m (escort mission only)."""
        if not getattr(self.scenario, "has_target", False):
            raise AttributeError(f"{self.scenario.name} has no target_position (escort only)")
        return self.sim.ball_position.copy()

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.config.dt

    @property
    def obs_slices(self) -> dict:
        """Named slices of one agent's observation, e.g.
        ``obs[..., env.obs_slices["barycenter_error"]]`` (:func:`.observe.obs_slices`)."""
        return obs_slices(self.config, self.scenario.feature_names)

    # ------------------------------------------------------------------ pieces
    def _expert_matrix(self):
        return self.sim.expert_actions("nsb") if self.config.expert_in_obs else None

    def _obs_matrix(self) -> np.ndarray:
        feats = self.scenario.agent_features(self.sim.snap)
        return build_observations(self.sim, feats, self._expert_matrix())

    def _info(self) -> dict:
        m = self.sim.metrics
        return {
            "task_errors": dict(m.errors),
            "collisions": int(m.collisions),
            "new_contacts": int(m.new_contacts),
            "min_separation": float(m.min_separation),
            "success": bool(m.success),
            "sim_time": float(m.time),
            "n_active": int(self.sim.alive.sum()),
            **step_costs(m.new_contacts, m.errors.get("obstacle", 0.0)),
        }

    def _check_started(self, what="step()"):
        if self.sim.world is None:
            raise RuntimeError(f"{what} called before reset()")

    def _check_action_matrix(self, a, name="action") -> np.ndarray:
        a = as_real_array(a, name)
        if a.shape != (self.n_robots, 2):
            if a.shape == (2 * self.n_robots,):
                a = a.reshape(self.n_robots, 2)
            else:
                raise ValueError(f"{name}: expected shape ({2 * self.n_robots},) (2 per robot), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name}: contains NaN or inf")
        return a

    # ------------------------------------------------------------------ rendering
    def render(self):
        """Render the current state: an (H, W, 3) uint8 frame ("rgb_array") or a window ("human")."""
        if self.render_mode is None:
            return None
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.scenario.arena(), human=self.render_mode == "human",
                                      fps=round(1.0 / self.config.dt))
        return self._renderer.draw(self.sim, self.scenario)

    def close(self):
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
