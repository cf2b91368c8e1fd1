"""PettingZoo ``ParallelEnv`` adapter: one agent per robot (``robot_0`` ... ``robot_{n-1}``).

* Action per agent: ``Box(-1, 1, (2,), float32)``, a planar velocity reference in the world frame,
  scaled by ``max_speed`` (0.40 m/s); the norm is saturated at ``max_speed``. Agents missing from
  the action dict get a zero reference; unknown agents, wrong shapes or NaN raise ``ValueError``.
* Observation per agent: see :mod:`nsb_gym.envs.core.observe` (float32, fixed size).
* Reward: the mission's shared team reward, the same for every agent; with the mission's
  ``agent_reward=True``, each agent's own (the agent's formation share in place of the team's
  formation error, the rest team terms).
* ``state()``: every agent's observation, concatenated in agent order.
* Lost robots (escort): by default an agent keeps its slot (``alive`` flag 0 in its observation,
  its actions ignored), so the agent set is fixed; ``remove_failed=True`` terminates the agent at
  the loss, and a robot that comes back is a **new agent**, ``robot_i_r1`` (PettingZoo never
  revives a terminated agent); ``possible_agents`` lists those names (the scenario's
  ``returns()``), and ``slot_of`` maps every name to its robot slot.
* Truncation when ``duration`` simulated seconds have elapsed; missions never terminate early.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .base import RENDER_MODES, MissionEnvCore, as_real_array

__all__ = ["NSBParallelEnv"]


class NSBParallelEnv(MissionEnvCore, ParallelEnv):
    """PettingZoo parallel environment of one NSB mission (see the mission module for details)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10, "is_parallelizable": True}

    def __init__(self, render_mode=None, **kwargs):
        self._init_core(render_mode, kwargs)
        self.metadata = dict(type(self).metadata, name=f"{self.scenario.name}_v0",
                             render_fps=round(1.0 / self.config.dt))
        # one agent per robot slot; with remove_failed, a robot that comes back after a loss is
        # a new agent (PettingZoo never revives a terminated one): robot_i, then robot_i_r1, ...
        self._robots = [f"robot_{i}" for i in range(self.n_robots)]
        returns = self.scenario.returns() if self.config.remove_failed else {}
        self._names = [[a] + [f"{a}_r{k}" for k in range(1, returns.get(i, 0) + 1)]
                       for i, a in enumerate(self._robots)]
        self.possible_agents = self._robots + [a for names in self._names for a in names[1:]]
        #: agent name -> its robot slot (the row of obs, actions and ``alive``)
        self.slot_of = {a: i for i, names in enumerate(self._names) for a in names}
        self._index = self.slot_of
        self._life = np.zeros(self.n_robots, dtype=np.intp)  # returns so far, per slot
        self._set_agents([])
        obs_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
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

    def reset(self, seed=None, options=None):
        """Rebuild the world; initial configuration drawn from ``seed``."""
        if seed is not None or self._np_random_core is None:
            self._np_random_core, _ = seeding.np_random(seed)
        self._record_reset([self._np_random_core], options)
        self.sim.reset(self._np_random_core)
        self._life[:] = 0
        self._set_agents(self._live_agents())
        self._obs = self._obs_matrix()
        info = self._info()
        alive = self.sim.alive.tolist()
        return self._obs_dict(), {a: dict(info, alive=alive[self._index[a]]) for a in self.agents}

    def _set_agents(self, agents):
        self.agents = agents
        self._agent_set = frozenset(agents)
        # their robots' rows, as a slice when every agent is live
        self._agent_rows = slice(None) if agents == self._robots else \
            np.array([self._index[a] for a in agents], dtype=np.intp)

    def _live_agents(self):
        if self.config.remove_failed:
            return [self._names[i][self._life[i]] for i in np.flatnonzero(self.sim.alive)]
        return list(self._robots)

    def _obs_dict(self, agents=None):
        """Agent -> its observation row, each an independent array (rows of one fresh copy)."""
        agents = self.agents if agents is None else agents
        if agents == self._robots:
            return dict(zip(agents, self._obs.copy()))
        rows = self._obs[[self._index[a] for a in agents]]
        return dict(zip(agents, rows))

    def _action_matrix(self, actions) -> np.ndarray:
        """The (n_robots, 2) float64 reference matrix of an action dict (zeros for missing agents);
        unknown or inactive agents, wrong shapes and NaN raise ``ValueError``."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions: expected a dict agent -> action (2,), got "
                             f"{type(actions).__name__}")
        a = np.zeros((self.n_robots, 2))
        if not actions:
            return a
        index, live = self._index, self._agent_set
        try:
            if len(actions) == len(self.agents) and list(actions) == self.agents:
                rows = self._agent_rows  # every live agent, in order (the usual dict)
            else:
                rows = [index[agent] for agent in actions if agent in live]
            x = np.asarray(list(actions.values()))
            if x.dtype.kind not in "biuf":
                raise TypeError  # complex, strings, objects: reported agent by agent below
            x = x.astype(np.float64)
        except Exception:  # reported agent by agent below
            rows, x = None, None
        # one vectorised check of the common case; any problem is reported agent by agent
        if rows is not None and x is not None and x.shape == (len(actions), 2) \
                and np.isfinite(x).all() and (type(rows) is slice or len(rows) == len(actions)):
            a[rows] = x
            return a
        for agent, act in actions.items():
            i = index.get(agent)
            if i is None or agent not in live:
                raise ValueError(f"actions: unknown or inactive agent {agent!r}; live agents: {self.agents}")
            x = as_real_array(act, f"actions[{agent!r}]")
            if x.shape != (2,):
                raise ValueError(f"actions[{agent!r}]: expected shape (2,), got {x.shape}")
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
        was_alive = self.sim.alive.copy()
        metrics = self.sim.step(a)
        self._record_step(a)
        reward = self.scenario.reward(metrics)
        per = self.scenario.agent_rewards(metrics, self.sim.snap, reward)  # live robots' own
        self._obs = self._obs_matrix()
        truncated = bool(self.sim.truncated)
        info = self._info()
        alive = self.sim.alive.tolist()
        index = self._index
        if self.config.remove_failed:
            for i in np.flatnonzero(self.sim.alive & ~was_alive):  # a robot back: a new agent
                if self._life[i] + 1 >= len(self._names[i]):
                    raise RuntimeError(f"robot {i} came back more often than the scenario's "
                                       f"returns() declares ({len(self._names[i]) - 1})")
                self._life[i] += 1
            live_list = self._live_agents()
            live = set(live_list)
            # agents that joined this step (a robot back in the arena) get entries too, so the
            # next actions can be computed from obs[agent] for every agent in self.agents
            joined = [] if truncated else [ag for ag in live_list if ag not in self._agent_set]
            report = before + joined
            terms = {ag: ag not in live for ag in report}
        else:
            report = before
            terms = dict.fromkeys(report, False)
        obs = self._obs_dict(report)
        rewards = dict.fromkeys(report, reward)
        if per is not None:
            row = np.cumsum(self.sim.alive) - 1  # robot index -> its row among the live ones
            for ag in report:
                i = index[ag]
                if self.sim.alive[i]:
                    rewards[ag] = float(per[row[i]])
        truncs = dict.fromkeys(report, truncated)
        # one independent info dict per agent (copies of the two possible ones)
        by_alive = (dict(info, alive=False), dict(info, alive=True))
        infos = {ag: by_alive[alive[index[ag]]].copy() for ag in report}
        if truncated:
            self._set_agents([])
        elif self.config.remove_failed:
            self._set_agents(live_list)
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _replay(self, record) -> None:
        self._np_random_core = self._generator(record["rng"][0])
        self.reset(options=record["options"])
        for a in record["actions"]:
            self.step({ag: a[self._index[ag]] for ag in self.agents})

    def state(self) -> np.ndarray:
        """Global state: all agents' observations concatenated (float32)."""
        return self._obs.reshape(-1).copy()

    def expert_actions(self, method: str = "nsb") -> dict:
        """Expert action of every live agent: ``method`` in "nsb", "layered", "motor_schema",
        from the measured positions with the mission's priorities and supervisor."""
        self._check_started("expert_actions()")
        a = self.sim.expert_actions(method).astype(np.float32)
        if self.agents == self._robots:
            return dict(zip(self.agents, a))
        return {ag: a[self._index[ag]] for ag in self.agents}
