"""Single environments as B = 1 of the batched core: a Gymnasium env and a PettingZoo parallel env
over one :class:`~nsb_gym.envs.core.vector.NSBVectorEnv` of one environment.

The missions built on the batched core only (the vessel fleet, MANET) get their single envs here:
one code path, the batched one, for all three APIs. Conventions are the ground missions' (see
:mod:`nsb_gym.envs.core.centralized` and :mod:`nsb_gym.envs.core.parallel`):

* :class:`SingleGymEnv`: one centralized agent; action ``Box(-1, 1, (d n,))`` with ``d`` the
  embodiment's ``action_dim`` (robot i at ``[d i, d i + d)``), observation the n agents' rows
  concatenated; ``info`` the env's entries as Python scalars and arrays (no ``_key`` masks, and
  no per-robot ``alive``: the ``alive`` property has it, as in the ground missions' env).
  ``reset(seed=s)`` seeds the environment's generator with ``s`` (the batched env's env 0 with
  the same seed replays it). Stepping after truncation raises (call ``reset``).
* :class:`SingleParallelEnv`: one agent per robot (``robot_0`` ...), action ``Box(-1, 1, (d,))``,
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

from .replay import ReplayCopy
from .spec import CutoffSpec
from .fields import check_reset_options
from .vector import RENDER_MODES, as_real_array

__all__ = ["SingleGymEnv", "SingleParallelEnv"]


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


class _ViewCore(ReplayCopy):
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
        obs, info = vec.reset()  # the view checked its options (none are read)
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
        """(n_active, 2) true positions m of the robots in the arena, in slot order (``alive``
        says which slots they are; the batched env keeps every slot)."""
        return self._vec.positions[0][self.alive]

    @property
    def headings(self) -> np.ndarray:
        """(n_active,) true headings rad of the robots in the arena."""
        return self._vec.headings[0][self.alive]

    @property
    def velocities(self) -> np.ndarray:
        """(n_active, 2) true velocities m/s of the robots in the arena."""
        return self._vec.velocities[0][self.alive]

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


class SingleGymEnv(CutoffSpec, _ViewCore, gym.Env):
    """Gymnasium env of one mission on the batched core, B = 1 (see the module docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10}

    def __init__(self, render_mode=None, **kwargs):
        self._init_view(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, render_fps=round(1.0 / self.config.dt))
        self.action_space = spaces.Box(-1.0, 1.0, (self.action_dim * self.n_robots,), np.float32)
        box = self._vec.single_observation_space
        self.observation_space = spaces.Box(box.low, box.high, dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        """Start an episode; the initial configuration is drawn from ``seed``."""
        check_reset_options(options)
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


class SingleParallelEnv(_ViewCore, ParallelEnv):
    """PettingZoo parallel env of one mission on the batched core, B = 1 (see the module
    docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}

    def __init__(self, render_mode=None, **kwargs):
        self._init_view(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, name=f"{self.scenario.name}_v0",
                             render_fps=round(1.0 / self.config.dt))
        # one agent per agent slot; with remove_failed, a robot that comes back after a loss is
        # a new agent (PettingZoo never revives a terminated one): robot_i, then robot_i_r1, ...
        self._robots = list(self.scenario.agent_names())
        self._remove = bool(getattr(self.config, "remove_failed", False))
        returns = self.scenario.returns() if self._remove else {}
        self._names = [[a] + [f"{a}_r{k}" for k in range(1, returns.get(i, 0) + 1)]
                       for i, a in enumerate(self._robots)]
        self.possible_agents = self._robots + [a for names in self._names for a in names[1:]]
        #: agent name -> its robot slot (the row of obs, actions and ``alive``)
        self.slot_of = {a: i for i, names in enumerate(self._names) for a in names}
        self._life = np.zeros(self.n_robots, dtype=np.intp)  # returns so far, per slot
        self._set_agents([])
        obs_space = spaces.Box(self._vec.obs_low, self._vec.obs_high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32)
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: act_space for a in self.possible_agents}
        box = self._vec.single_observation_space  # every agent's bounds, in slot order
        self.state_space = spaces.Box(box.low, box.high, dtype=np.float32)
        self._obs = np.zeros((self.n_robots, self.obs_dim), np.float32)

    def observation_space(self, agent):
        """The (shared) observation space of ``agent``."""
        return self._obs_spaces[agent]

    def action_space(self, agent):
        """The (shared) action space of ``agent``."""
        return self._act_spaces[agent]

    def _set_agents(self, agents):
        self.agents = agents
        self._agent_set = frozenset(agents)
        # their robots' rows, as a slice when every agent is live
        self._agent_rows = slice(None) if agents == self._robots else \
            np.array([self.slot_of[a] for a in agents], dtype=np.intp)

    def _live_agents(self, alive):
        if self._remove:
            return [self._names[i][self._life[i]] for i in np.flatnonzero(alive)]
        return list(self._robots)

    def _obs_dict(self, agents):
        """Agent -> its observation row, each an independent array (rows of one fresh copy)."""
        if agents == self._robots:
            return dict(zip(agents, self._obs.copy(), strict=True))
        rows = self._obs[[self.slot_of[a] for a in agents]]
        return dict(zip(agents, rows, strict=True))

    @staticmethod
    def _infos(info, agents, slot_of, alive):
        """One independent info dict per agent (copies of the two possible ones)."""
        by_alive = (dict(info, alive=False), dict(info, alive=True))
        return {ag: by_alive[alive[slot_of[ag]]].copy() for ag in agents}

    def reset(self, seed=None, options=None):
        """Start an episode; the initial configuration is drawn from ``seed``."""
        check_reset_options(options, strict=False, settings=vars(self.config))
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        self._record_reset([self._rng], options)
        obs, info = self._reset_vec(self._rng, options)
        self._life[:] = 0
        info = _scalar_info(info)
        alive = info.pop("alive").tolist()
        self._set_agents(self._live_agents(alive))
        self._obs = obs[0].reshape(self.n_robots, self.obs_dim)
        return self._obs_dict(self.agents), self._infos(info, self.agents, self.slot_of, alive)

    def _action_matrix(self, actions) -> np.ndarray:
        """The (n, d) float64 action matrix of an action dict (zeros for missing agents);
        unknown or inactive agents, wrong shapes and NaN raise ``ValueError``."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict agent -> action ({self.action_dim},), "
                             f"got {type(actions).__name__}")
        d = self.action_dim
        a = np.zeros((self.n_robots, d))
        if not actions:
            return a
        slot_of, live = self.slot_of, self._agent_set
        try:
            if len(actions) == len(self.agents) and list(actions) == self.agents:
                rows = self._agent_rows  # every live agent, in order (the usual dict)
            else:
                rows = [slot_of[agent] for agent in actions if agent in live]
            x = np.asarray(list(actions.values()))
            if x.dtype.kind not in "biuf":
                raise TypeError  # complex, strings, objects: reported agent by agent below
            x = x.astype(np.float64)
        except Exception:  # reported agent by agent below
            rows, x = None, None
        # one vectorised check of the common case; any problem is reported agent by agent
        if rows is not None and x is not None and x.shape == (len(actions), d) \
                and np.isfinite(x).all() and (type(rows) is slice or len(rows) == len(actions)):
            a[rows] = x
            return a
        for agent, act in actions.items():
            i = slot_of.get(agent) if isinstance(agent, str) else None
            if i is None or agent not in live:
                raise ValueError(f"actions: unknown or inactive agent {agent!r}; live agents: "
                                 f"{self.agents}")
            x = as_real_array(act, f"actions[{agent!r}]")
            if x.shape != (d,):
                raise ValueError(f"actions[{agent!r}]: expected shape ({d},), got {x.shape}")
            if not np.isfinite(x).all():
                raise ValueError(f"actions[{agent!r}]: contains NaN or inf")
            a[i] = x
        return a

    def step(self, actions):
        """Apply a dict agent -> action; returns obs, rewards, terminations, truncations, infos."""
        if not self.agents:
            raise RuntimeError("step() called with no live agents: call reset() first")
        a = self._action_matrix(actions)
        before = self.agents
        was_alive = self._vec.sim.alive[0, :self.n_robots].copy()
        obs, rew, _, trunc, info = self._step_vec(a.reshape(-1))
        truncated = bool(trunc[0])
        self._obs = obs[0].reshape(self.n_robots, self.obs_dim)
        info = _scalar_info(info)
        alive_arr = info.pop("alive")
        alive = alive_arr.tolist()
        per = info.get("agent_rewards")
        if self._remove:
            for i in np.flatnonzero(alive_arr & ~was_alive):  # a robot back: a new agent
                if self._life[i] + 1 >= len(self._names[i]):
                    raise RuntimeError(f"robot {i} came back more often than the scenario's "
                                       f"returns() declares ({len(self._names[i]) - 1})")
                self._life[i] += 1
            live_list = self._live_agents(alive)
            live = set(live_list)
            # agents that joined this step (a robot back in the arena) get entries too, so the
            # next actions can be computed from obs[agent] for every agent in self.agents
            joined = [] if truncated else [ag for ag in live_list if ag not in self._agent_set]
            report = before + joined
            terms = {ag: ag not in live for ag in report}
        else:
            report = before
            terms = dict.fromkeys(report, False)
        r = float(rew[0])
        rewards = dict.fromkeys(report, r)
        if per is not None:
            for ag in report:
                i = self.slot_of[ag]
                if alive[i]:
                    rewards[ag] = float(per[i])
        out = (self._obs_dict(report), rewards, terms, dict.fromkeys(report, truncated),
               self._infos(info, report, self.slot_of, alive))
        if truncated:
            self._set_agents([])
        elif self._remove:
            self._set_agents(live_list)
        return out

    def _replay(self, record) -> None:
        self._rng = self._generator(record["rng"][0])
        self.reset(options=record["options"])
        for a in record["actions"]:
            a = a.reshape(self.n_robots, self.action_dim)
            self.step({ag: a[self.slot_of[ag]] for ag in self.agents})

    def state(self) -> np.ndarray:
        """Global state: all agents' observations concatenated (float32)."""
        return self._obs.reshape(-1).copy()

    def expert_actions(self, method: str = "nsb") -> dict:
        """Expert action of every live agent (``method`` in "nsb", "layered", "motor_schema")."""
        self._check_started("expert_actions()")
        a = self._vec.expert_action(method)[0].reshape(self.n_robots, self.action_dim)
        if self.agents == self._robots:
            return dict(zip(self.agents, a, strict=True))
        return {ag: a[self.slot_of[ag]] for ag in self.agents}
