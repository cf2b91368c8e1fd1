"""Single environments as B = 1 of the batched core: a Gymnasium env and a PettingZoo parallel env
over one :class:`~nsb_gym.envs.core.vector.NSBVectorEnv` of one environment.

The missions built on the batched core only (the vessel fleet, MANET) get their single envs here:
one code path, the batched one, for all three APIs. Conventions are the ground missions' (see
:mod:`nsb_gym.envs.core.centralized` and :mod:`nsb_gym.envs.core.parallel`):

* :class:`BatchGymEnv`: one centralized agent; action ``Box(-1, 1, (d n,))`` with ``d`` the
  embodiment's ``action_dim`` (robot i at ``[d i, d i + d)``), observation the n agents' rows
  concatenated; ``info`` the env's entries as Python scalars and arrays (no ``_key`` masks, and
  no per-robot ``alive``: the ``alive`` property has it, as in the ground missions' env).
  ``reset(seed=s)`` seeds the environment's generator with ``s`` (the batched env's env 0 with
  the same seed replays it). Stepping after truncation raises (call ``reset``).
* :class:`BatchParallelEnv`: one agent per robot (``robot_0`` ...), action ``Box(-1, 1, (d,))``,
  the team reward (or the mission's per-agent rewards), fixed agents with ``info["alive"]``;
  ``state()`` the agents' observations concatenated.
* Both: ``expert_action(s)``, ``positions``, ``headings``, ``alive``, ``sim_time``, rendering,
  and copies by replay (:mod:`nsb_gym.envs.core.replay`).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .base import RENDER_MODES, as_real_array
from .replay import ReplayCopy
from .spec import CutoffSpec

__all__ = ["BatchGymEnv", "BatchParallelEnv", "single_api"]


def _scalar_info(info: dict) -> dict:
    """Env 0's entries of a batched ``info`` (``_key`` masks dropped; (1,) -> a Python scalar,
    (1, ...) -> its (...) array; nested dicts likewise)."""
    out = {}
    for k, v in info.items():
        if k.startswith("_"):
            continue
        if isinstance(v, dict):
            out[k] = _scalar_info(v)
        else:
            v = np.asarray(v)[0]
            out[k] = v.item() if v.ndim == 0 else v.copy()
    return out


class _BatchViewCore(ReplayCopy):
    """The B = 1 batched env behind a single-env adapter (``vector_cls`` set per mission)."""

    vector_cls = None

    def _init_view(self, render_mode, kwargs):
        self._vec = vec = self.vector_cls(num_envs=1, render_mode=render_mode, **kwargs)
        self.config, self.scenario, self.sim = vec.config, vec.scenario, vec.sim
        self.n_robots, self.obs_dim, self.action_dim = vec.n_robots, vec.obs_dim, vec.action_dim
        self.render_mode = render_mode
        self._rng = None
        self._done = False

    def _init_kwargs(self) -> dict:
        import dataclasses

        return dict(dataclasses.asdict(self.config), render_mode=self.render_mode)

    def _reset_vec(self, rng, options):
        vec = self._vec
        vec.sim.rngs = [rng]
        vec._started = True  # reset(seed=None) keeps the generator set above
        obs, info = vec.reset(options=options)
        self._done = False
        return obs, info

    def _step_vec(self, a):
        if not self._vec._started:
            raise RuntimeError("step() called before reset()")
        if self._done:
            raise RuntimeError(f"step() after the episode ended (truncated at duration = "
                               f"{self.config.duration} s): call reset()")
        out = self._vec.step(a[None])
        self._record_step(a)
        self._done = bool(out[2][0] or out[3][0])
        return out

    def _check_started(self, what):
        if not self._vec._started:
            raise RuntimeError(f"{what} called before reset()")

    # typed state -----------------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        """(n, 2) true positions m."""
        return self._vec.positions[0]

    @property
    def headings(self) -> np.ndarray:
        """(n,) true headings rad."""
        return self._vec.headings[0]

    @property
    def alive(self) -> np.ndarray:
        """(n,) bool, robots in the arena."""
        return self._vec.alive[0]

    @property
    def sim_time(self) -> float:
        """Simulated time, s."""
        return float(self._vec.sim_time[0])

    @property
    def obs_slices(self) -> dict:
        """Named slices of one agent's observation (the batched env's)."""
        return self._vec.obs_slices

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.config.dt

    def render(self):
        """Render the environment: an (H, W, 3) uint8 frame ("rgb_array") or a window."""
        return self._vec.render()

    def close(self):
        """Close the render window, if any."""
        self._vec.close()


class BatchGymEnv(CutoffSpec, _BatchViewCore, gym.Env):
    """Gymnasium env of one mission on the batched core, B = 1 (see the module docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, render_mode=None, **kwargs):
        self._init_view(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, render_fps=round(1.0 / self.config.dt))
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim * self.n_robots,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim * self.n_robots,),
                                            np.float32)

    def reset(self, *, seed=None, options=None):
        """Start an episode; the initial configuration is drawn from ``seed``."""
        super().reset(seed=seed)
        self._record_reset([self.np_random], options)
        obs, info = self._reset_vec(self.np_random, options)
        return obs[0], self._gym_info(info)

    def step(self, action):
        """Apply the stacked actions of all robots ((d n,) or (n, d))."""
        a = as_real_array(action, "action")
        n, d = self.n_robots, self.action_dim
        if a.shape not in ((d * n,), (n, d)):
            raise ValueError(f"action: expected shape ({d * n},) ({d} per robot), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("action: contains NaN or inf")
        obs, rew, term, trunc, info = self._step_vec(a.reshape(-1))
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), self._gym_info(info)

    @staticmethod
    def _gym_info(info):
        # the ground missions' Gymnasium info has no per-robot "alive" (the property has it)
        out = _scalar_info(info)
        out.pop("alive", None)
        return out

    def _replay(self, record) -> None:
        self._np_random = self._generator(record["rng"][0])
        self.reset(options=record["options"])
        for a in record["actions"]:
            self.step(a)

    def expert_action(self, method: str = "nsb") -> np.ndarray:
        """Expert action (d n,) float32 of ``method`` ("nsb", "layered", "motor_schema")."""
        self._check_started("expert_action()")
        return self._vec.expert_action(method)[0]


class BatchParallelEnv(_BatchViewCore, ParallelEnv):
    """PettingZoo parallel env of one mission on the batched core, B = 1 (see the module
    docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}

    def __init__(self, render_mode=None, **kwargs):
        self._init_view(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, name=f"{self.scenario.name}_v0",
                             render_fps=round(1.0 / self.config.dt))
        self.possible_agents = list(self.scenario.agent_names())
        self.slot_of = {a: i for i, a in enumerate(self.possible_agents)}
        self.agents = []
        obs_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (self.obs_dim * self.n_robots,), np.float32)
        self._obs = np.zeros((self.n_robots, self.obs_dim), np.float32)

    def observation_space(self, agent):
        """The (shared) observation space of ``agent``."""
        return self._obs_spaces[agent]

    def action_space(self, agent):
        """The (shared) action space of ``agent``."""
        return self._act_spaces[agent]

    def _infos(self, info):
        alive = info.pop("alive")
        return {a: dict(info, alive=bool(alive[i])) for i, a in enumerate(self.agents)}

    def reset(self, seed=None, options=None):
        """Start an episode; the initial configuration is drawn from ``seed``."""
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        self._record_reset([self._rng], options)
        obs, info = self._reset_vec(self._rng, options)
        self.agents = list(self.possible_agents)
        self._obs = obs[0].reshape(self.n_robots, self.obs_dim)
        return dict(zip(self.agents, self._obs.copy(), strict=True)), self._infos(_scalar_info(info))

    def _action_matrix(self, actions) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict agent -> action ({self.action_dim},), "
                             f"got {type(actions).__name__}")
        a = np.zeros((self.n_robots, self.action_dim))
        for agent, act in actions.items():
            i = self.slot_of.get(agent) if isinstance(agent, str) else None
            if i is None or agent not in self.agents:
                raise ValueError(f"actions: unknown or inactive agent {agent!r}; live agents: "
                                 f"{self.agents}")
            x = as_real_array(act, f"actions[{agent!r}]")
            if x.shape != (self.action_dim,):
                raise ValueError(f"actions[{agent!r}]: expected shape ({self.action_dim},), got "
                                 f"{x.shape}")
            if not np.isfinite(x).all():
                raise ValueError(f"actions[{agent!r}]: contains NaN or inf")
            a[i] = x
        return a

    def step(self, actions):
        """Apply a dict agent -> action; returns obs, rewards, terminations, truncations, infos."""
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        a = self._action_matrix(actions)
        obs, rew, term, trunc, info = self._step_vec(a.reshape(-1))
        agents = self.agents
        self._obs = obs[0].reshape(self.n_robots, self.obs_dim)
        per = info.get("agent_rewards")
        rewards = dict.fromkeys(agents, float(rew[0])) if per is None else \
            {ag: float(per[0, i]) for i, ag in enumerate(agents)}
        infos = self._infos(_scalar_info(info))
        out = (dict(zip(agents, self._obs.copy(), strict=True)), rewards,
               dict.fromkeys(agents, bool(term[0])), dict.fromkeys(agents, bool(trunc[0])), infos)
        if term[0] or trunc[0]:
            self.agents = []
        return out

    def _replay(self, record) -> None:
        self._rng = self._generator(record["rng"][0])
        self.reset(options=record["options"])
        for a in record["actions"]:
            a = a.reshape(self.n_robots, self.action_dim)
            self.step({ag: a[i] for i, ag in enumerate(self.agents)})

    def state(self) -> np.ndarray:
        """Global state: all agents' observations concatenated (float32)."""
        return self._obs.reshape(-1).copy()

    def expert_actions(self, method: str = "nsb") -> dict:
        """Expert action of every live agent (``method`` in "nsb", "layered", "motor_schema")."""
        self._check_started("expert_actions()")
        a = self._vec.expert_action(method)[0].reshape(self.n_robots, self.action_dim)
        return {ag: a[i] for i, ag in enumerate(self.agents)}


def single_api(vector_cls, module_name: str, mixin=None):
    """``(raw_env, GymEnv, parallel_env, env)`` of a batched-core mission, as
    :func:`~nsb_gym.envs.core.api.mission_api` gives for the ground missions; ``mixin``: an
    optional class of mission attributes for both single envs (it reads ``self._vec``)."""
    from pettingzoo.utils.conversions import aec_wrapper_fn

    doc = vector_cls.__doc__
    attrs = {"vector_cls": vector_cls, "scenario_cls": vector_cls.scenario_cls,
             "__module__": module_name, "__doc__": doc}
    pre = () if mixin is None else (mixin,)
    raw_env = type("raw_env", pre + (BatchParallelEnv,), dict(attrs))
    gym_env = type("GymEnv", pre + (BatchGymEnv,), dict(attrs))

    def parallel_env(**kwargs):
        return raw_env(**kwargs)

    parallel_env.__doc__ = f"{vector_cls.scenario_cls.name} as a PettingZoo ParallelEnv."
    parallel_env.__module__ = module_name
    return raw_env, gym_env, parallel_env, aec_wrapper_fn(parallel_env)
