"""Stable-Baselines3 adapter: one shared policy over every agent of PettingZoo mission envs.

:class:`SharedPolicyVecEnv` turns ``k`` copies of a parallel env with ``n`` agents into an SB3
``VecEnv`` of ``k * n`` entries (env-major: entry ``j * n + i`` is agent i of copy j), so PPO trains
one policy on all agents' experience (parameter sharing). Written here rather than through
SuperSuit's ``pettingzoo_env_to_vec_env_v1``, which is not a dependency, does not pass seeds
through SB3's ``VecEnv.seed`` and drops the ``TimeLimit.truncated`` flag SB3 uses to bootstrap at
truncation.

Requirements: the agent set is fixed during an episode (the missions' default
``remove_failed=False``) and all agents share one observation and one action space. Every agent
gets the team reward; all agents of a copy end together (truncation at ``duration``), the copy is
reset, and each entry's ``info`` then holds ``terminal_observation`` and ``TimeLimit.truncated``.

Requires the ``train`` extra (stable-baselines3).
"""

from __future__ import annotations

from copy import deepcopy

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

__all__ = ["SharedPolicyVecEnv"]


class SharedPolicyVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``k`` PettingZoo parallel envs (built by ``env_fns``), one entry per agent.

    Args:
        env_fns: callables returning parallel envs (e.g. ``lambda: ResidualNSBParallel(
            rigid_formation_v0.parallel_env(variant="hard"))``).
    """

    def __init__(self, env_fns):
        self.envs = [fn() for fn in env_fns]
        if not self.envs:
            raise ValueError("env_fns: expected at least one env factory")
        first = self.envs[0]
        self.agents = list(first.possible_agents)
        self.n_agents = len(self.agents)
        for e in self.envs:
            if list(e.possible_agents) != self.agents:
                raise ValueError("env_fns: every env must have the same possible_agents")
            if getattr(getattr(e.unwrapped, "config", None), "remove_failed", False):
                raise ValueError("SharedPolicyVecEnv needs a fixed agent set: use remove_failed=False")
        obs_space = first.observation_space(self.agents[0])
        act_space = first.action_space(self.agents[0])
        for a in self.agents:
            if first.observation_space(a) != obs_space or first.action_space(a) != act_space:
                raise ValueError("SharedPolicyVecEnv needs one observation and one action space for all agents")
        self.render_mode = getattr(first, "render_mode", None)
        super().__init__(len(self.envs) * self.n_agents, obs_space, act_space)
        self._actions = None
        self._obs = np.zeros((self.num_envs,) + obs_space.shape, dtype=obs_space.dtype)

    # ------------------------------------------------------------------ helpers
    def _put(self, j, obs):
        for i, a in enumerate(self.agents):
            self._obs[j * self.n_agents + i] = obs[a]

    def _reset_one(self, j, seed=None):
        obs, infos = self.envs[j].reset(seed=seed)
        if list(self.envs[j].agents) != self.agents:
            raise RuntimeError("SharedPolicyVecEnv: the env's agent set changed on reset")
        self._put(j, obs)
        return infos

    # ------------------------------------------------------------------ VecEnv API
    def reset(self):
        """Reset every copy (with the seeds set by :meth:`seed`, once)."""
        seeds = self._seeds if self._seeds else [None] * self.num_envs
        self.reset_infos = []
        for j in range(len(self.envs)):
            infos = self._reset_one(j, seeds[j * self.n_agents])
            self.reset_infos += [infos.get(a, {}) for a in self.agents]
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions):
        """Store the actions (num_envs, 2) for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self):
        """Step every copy; reset copies whose episode ended (SB3 auto-reset semantics)."""
        n = self.n_agents
        rews = np.zeros(self.num_envs, np.float32)
        dones = np.zeros(self.num_envs, bool)
        infos = [None] * self.num_envs
        for j, env in enumerate(self.envs):
            acts = {a: self._actions[j * n + i] for i, a in enumerate(self.agents) if a in env.agents}
            obs, r, term, trunc, inf = env.step(acts)
            missing = [a for a in self.agents if a not in obs]
            if missing:
                raise RuntimeError(f"SharedPolicyVecEnv: agents {missing} left mid-episode; "
                                   "use remove_failed=False")
            self._put(j, obs)
            done = not env.agents
            for i, a in enumerate(self.agents):
                k = j * n + i
                rews[k] = r[a]
                infos[k] = dict(inf.get(a, {}))
                dones[k] = done
                if done:
                    infos[k]["TimeLimit.truncated"] = bool(trunc[a]) and not bool(term[a])
                    infos[k]["terminal_observation"] = self._obs[k].copy()
            if done:
                self._reset_one(j)
        return self._obs.copy(), rews, dones, infos

    def close(self):
        """Close every copy."""
        for e in self.envs:
            e.close()

    def _targets(self, indices):
        # entries map to their copy; each copy appears once
        idx = self._get_indices(indices)
        return [self.envs[j] for j in sorted({i // self.n_agents for i in idx})], len(idx)

    def get_attr(self, attr_name, indices=None):
        """Attribute of the copy behind each entry."""
        return [getattr(self.envs[i // self.n_agents], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        """Set an attribute on the copies behind the entries."""
        for e in self._targets(indices)[0]:
            setattr(e, attr_name, deepcopy(value))

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        """Call a method of the copy behind each entry."""
        return [getattr(self.envs[i // self.n_agents], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        """Whether the copy behind each entry is wrapped by ``wrapper_class`` (PettingZoo wrappers)."""
        out = []
        for i in self._get_indices(indices):
            e, found = self.envs[i // self.n_agents], False
            while e is not None and not found:
                found = isinstance(e, wrapper_class)
                e = vars(e).get("env")
            out.append(found)
        return out

    def get_images(self):
        """One frame per copy (its ``render()``)."""
        return [e.render() for e in self.envs]
