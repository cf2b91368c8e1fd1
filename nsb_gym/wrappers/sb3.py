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

from collections.abc import Callable, Sequence
from copy import deepcopy
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

__all__ = ["SharedPolicyVecEnv", "BatchedVecEnv", "check_torch_threads", "set_torch_threads"]

#: whether :func:`check_torch_threads` has run in this process (it warns once); the trainers set
#: it after choosing the thread count themselves
TORCH_THREADS_CHECKED = False


def set_torch_threads(n: int) -> None:
    """``torch.set_num_threads(max(1, n))``, a run's own choice: :func:`check_torch_threads`
    then does not warn (the trainers and the evaluation call this)."""
    global TORCH_THREADS_CHECKED
    import torch

    torch.set_num_threads(max(1, int(n)))
    TORCH_THREADS_CHECKED = True


def check_torch_threads() -> None:
    """Warn once per process when torch runs on more than one thread.

    With the small MLP policies of these envs on a CPU, torch's threads compete with the
    simulation's NumPy and Pymunk work: on a 2-core machine ``PPO.learn(3072)`` over a
    :class:`SharedPolicyVecEnv` took 40 s with torch's default threads against 1.9 s after
    ``torch.set_num_threads(1)`` (issue 25). ``nsb-gym train`` sets it (``--torch-threads``).
    """
    global TORCH_THREADS_CHECKED
    if TORCH_THREADS_CHECKED:
        return
    TORCH_THREADS_CHECKED = True
    import sys
    import warnings

    torch = sys.modules.get("torch")
    if torch is not None and torch.get_num_threads() > 1:
        warnings.warn(f"torch runs on {torch.get_num_threads()} threads; with these envs' small "
                      f"policies on a CPU, torch.set_num_threads(1) before training is often "
                      f"10-20x faster (measured: 40 s against 1.9 s for PPO.learn(3072) on 2 "
                      f"cores)", RuntimeWarning, stacklevel=3)


class SharedPolicyVecEnv(VecEnv):
    """SB3 ``VecEnv`` over ``k`` PettingZoo parallel envs (built by ``env_fns``), one entry per agent.

    Args:
        env_fns: callables returning parallel envs (e.g. ``lambda: ResidualNSBParallel(
            rigid_formation_v0.parallel_env(variant="hard"))``).
    """

    def __init__(self, env_fns: Sequence[Callable[[], Any]]):
        check_torch_threads()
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
        self._actions: np.ndarray | None = None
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
    def reset(self) -> VecEnvObs:
        """Reset every copy (with the seeds set by :meth:`seed`, once)."""
        seeds = self._seeds if self._seeds else [None] * self.num_envs
        self.reset_infos = []
        for j in range(len(self.envs)):
            infos = self._reset_one(j, seeds[j * self.n_agents])
            self.reset_infos += [infos.get(a, {}) for a in self.agents]
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (num_envs, 2) for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every copy; reset copies whose episode ended (SB3 auto-reset semantics)."""
        actions = self._actions
        assert actions is not None, "step_wait() before step_async()"
        n = self.n_agents
        rews = np.zeros(self.num_envs, np.float32)
        dones = np.zeros(self.num_envs, bool)
        infos: list[dict] = [{}] * self.num_envs  # every entry is replaced below
        for j, env in enumerate(self.envs):
            acts = {a: actions[j * n + i] for i, a in enumerate(self.agents) if a in env.agents}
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

    def close(self) -> None:
        """Close every copy."""
        for e in self.envs:
            e.close()

    def _targets(self, indices):
        # entries map to their copy; each copy appears once
        idx = self._get_indices(indices)
        return [self.envs[j] for j in sorted({i // self.n_agents for i in idx})], len(idx)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the copy behind each entry."""
        return [getattr(self.envs[i // self.n_agents], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the copies behind the entries."""
        for e in self._targets(indices)[0]:
            setattr(e, attr_name, deepcopy(value))

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the copy behind each entry."""
        return [getattr(self.envs[i // self.n_agents], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether the copy behind each entry is wrapped by ``wrapper_class`` (PettingZoo wrappers)."""
        out = []
        for i in self._get_indices(indices):
            e, found = self.envs[i // self.n_agents], False
            while e is not None and not found:
                found = isinstance(e, wrapper_class)
                e = vars(e).get("env")
            out.append(found)
        return out

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per copy (its ``render()``)."""
        return [e.render() for e in self.envs]


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` over one native batched env (:class:`~nsb_gym.envs.core.vector.NSBVectorEnv`),
    the B environments stepped in one call (no Python loop over envs).

    Two forms (``policy``):

    * ``"centralized"``: one entry per environment, the centralized observation (n * obs_dim,) and
      action (2 n,) of the Gymnasium env;
    * ``"shared"``: one entry per robot slot (entry ``b * n + i`` is robot i of env b), the agent's
      observation (obs_dim,) and action (2,), for one policy shared by every robot (parameter
      sharing). A lost robot keeps its entry: its observation is all zeros (alive flag 0), its
      action is ignored, it gets the team reward, and ``info["alive"]`` is False; all entries of an
      env end together.

    Every entry gets its env's team reward, or with the mission's ``agent_reward=True`` (shared
    form) its robot's own reward (``info["agent_rewards"]`` of the native env). Episodes end by truncation at ``duration`` (or a
    mission's termination); the env is reset in the same step (SB3 semantics) and the entry's
    info holds ``terminal_observation`` and ``TimeLimit.truncated``. ``seed(s)`` seeds env b with
    ``s + b`` at the next reset, as the native env does.

    Residual RL: ``venv`` may be a :class:`~nsb_gym.wrappers.residual.ResidualNSBVector` over the
    native env (or ``residual=dict(scale=..., project=...)`` wraps it here). The actions are then
    the residuals; with the wrapper's ``expert_in_obs`` the centralized observation ends with the
    env's expert action (2 n) and a shared entry's with its robot's own (2), as
    :class:`~nsb_gym.wrappers.residual.ResidualNSBParallel`; each entry's info gains the
    wrapper's entries (``expert_action``, ``residual``, ``applied_action``: the env's (2 n,) or
    the robot's (2,); ``null_violation``, ``projection_broken``, ``saturated``,
    ``n_projection_broken``: the env's).

    Args:
        venv: an NSBVectorEnv built with ``autoreset_mode=AutoresetMode.SAME_STEP``, a Gymnasium
            vector wrapper of one (e.g. ResidualNSBVector; ``venv.unwrapped`` is the native env),
            or the Gymnasium id of a batched mission, built here with ``num_envs`` and
            ``**kwargs``.
        policy: "centralized" or "shared".
        residual: None, or the keyword arguments of ResidualNSBVector to wrap ``venv`` with.
    """

    def __init__(self, venv: Any, policy: str = "centralized", num_envs: int | None = None,
                 residual: dict | None = None, **kwargs: Any):
        from gymnasium import spaces
        from gymnasium.vector import AutoresetMode

        check_torch_threads()
        if isinstance(venv, str):
            import gymnasium as gym

            venv = gym.make_vec(venv, num_envs=num_envs or 1, vectorization_mode="vector_entry_point",
                                autoreset_mode=AutoresetMode.SAME_STEP, **kwargs).unwrapped
        elif num_envs is not None or kwargs:
            raise ValueError("num_envs and kwargs are only used with a Gymnasium id")
        native = getattr(venv, "unwrapped", venv)
        if getattr(native, "autoreset_mode", None) != AutoresetMode.SAME_STEP:
            raise ValueError("venv: expected a native nsb_gym batched env built with "
                             "autoreset_mode=AutoresetMode.SAME_STEP")
        if policy not in ("centralized", "shared"):
            raise ValueError(f"policy: expected 'centralized' or 'shared', got {policy!r}")
        if residual is not None:
            if not isinstance(residual, dict):
                raise ValueError(f"residual: expected None or a dict of ResidualNSBVector "
                                 f"kwargs, got {type(residual).__name__}")
            from .residual import ResidualNSBVector

            venv = ResidualNSBVector(venv, **residual)
        self.venv, self.native, self.policy = venv, native, policy
        self.B, self.n = native.num_envs, native.n_robots
        self.residual = _residual_of(venv)
        # the residual wrapper appends the expert action (2 n) to every observation
        self._expert_cols = self.residual is not None and self.residual.expert_in_obs
        if policy == "centralized":
            obs_space, act_space, entries = venv.single_observation_space, \
                venv.single_action_space, self.B
        else:
            dim = native.obs_dim
            got = venv.single_observation_space.shape[0]
            if got != self.n * (dim + 2 * self._expert_cols):
                raise ValueError(f"venv: the shared-policy form needs the native observation "
                                 f"(n * obs_dim = {self.n * dim}), with the residual wrapper's "
                                 f"expert action if any; got {got} entries per env")
            # one agent's block of the native space (every agent's bounds are the same)
            box = native.single_observation_space
            low, high = box.low[:dim], box.high[:dim]
            if self._expert_cols:
                low = np.concatenate([low, -np.ones(2, np.float32)])
                high = np.concatenate([high, np.ones(2, np.float32)])
            obs_space = spaces.Box(low, high, dtype=np.float32)
            act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
            entries = self.B * self.n
        self.render_mode = venv.render_mode
        super().__init__(entries, obs_space, act_space)
        self._actions: np.ndarray | None = None

    def _entries(self, obs):
        if self.policy == "centralized":
            return obs
        if not self._expert_cols:
            return obs.reshape(self.B * self.n, -1)
        B, n = self.B, self.n
        k = n * self.native.obs_dim
        own = obs[:, :k].reshape(B, n, -1)
        expert = obs[:, k:].reshape(B, n, 2)
        return np.concatenate([own, expert], axis=2).reshape(B * n, -1)

    def _per_entry(self, x):
        """(B,) per-env values as one value per entry."""
        return x if self.policy == "centralized" else np.repeat(x, self.n)

    def _infos(self, info):
        """One info dict per entry, from the native vector info (the single env's keys)."""
        B, n = self.B, self.n
        errs = {k: v.tolist() for k, v in info["task_errors"].items()}
        cols = {k: info[k].tolist() for k in ("collisions", "new_contacts", "min_separation",
                                              "success", "sim_time", "n_active")}
        per_env = [dict({k: c[b] for k, c in cols.items()},
                        task_errors={k: e[b] for k, e in errs.items()}) for b in range(B)]
        own = [k for k in _RESIDUAL_ROBOT_KEYS if k in info]
        team = [k for k in _RESIDUAL_TEAM_KEYS if k in info]
        if own or team:
            has = {k: info.get("_" + k, np.ones(B, dtype=bool)) for k in own + team}
            vals = {k: info[k].tolist() for k in team}
            for b in range(B):
                per_env[b].update({k: vals[k][b] for k in team if has[k][b]})
        if self.policy == "centralized":
            for k in own:
                for b in np.flatnonzero(has[k]):
                    per_env[b][k] = info[k][b].copy()
            return per_env
        alive = info["alive"].tolist()  # of the step these infos are of (final or current)
        out = [dict(per_env[b], alive=alive[b][i]) for b in range(B) for i in range(n)]
        for k in own:
            rows = info[k].reshape(B, n, 2)
            for b in np.flatnonzero(has[k]):
                for i in range(n):
                    out[b * n + i][k] = rows[b, i].copy()
        return out

    def reset(self) -> VecEnvObs:
        """Reset every env (env b seeded ``s + b`` after :meth:`seed`)."""
        seed = None
        if self._seeds and self._seeds[0] is not None:
            seed = int(self._seeds[0])
        obs, info = self.venv.reset(seed=seed)
        self.reset_infos = self._infos(info)
        self._reset_seeds()
        self._reset_options()
        return self._entries(obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions, (num_envs, action dim), for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every env; reset those whose episode ended (SB3 auto-reset semantics)."""
        assert self._actions is not None, "step_wait() before step_async()"
        a = self._actions.reshape(self.B, 2 * self.n)
        obs, rew, term, trunc, info = self.venv.step(a)
        done = term | trunc
        src = info["final_info"] if done.any() else info
        infos = self._infos(src)
        if done.any():
            final = self._entries(info["final_obs"])
            dones = self._per_entry(done)
            truncs = self._per_entry(trunc & ~term)
            for k in np.flatnonzero(dones):
                infos[k]["terminal_observation"] = final[k].copy()
                infos[k]["TimeLimit.truncated"] = bool(truncs[k])
            # entries of envs that did not end keep their current infos
            if not done.all():
                now = self._infos(info)
                for k in np.flatnonzero(~dones):
                    infos[k] = now[k]
        rewards = self._per_entry(rew)
        if self.policy == "shared" and "agent_rewards" in info:
            # agent_reward: each robot's own reward (the final step's for envs that ended)
            per = info["agent_rewards"]
            if done.any():
                per = np.where(done[:, None], info["final_info"]["agent_rewards"], per)
            rewards = per.reshape(-1)
        return (self._entries(obs), rewards.astype(np.float32),
                self._per_entry(done), infos)

    def close(self) -> None:
        """Close the native env."""
        self.venv.close()

    def _owner(self, name):
        """The outermost env of the chain (wrappers, then the native env) that has ``name``.

        The native env if none has it.
        """
        for e in _chain(self.venv):
            if hasattr(e, name):
                return e
        return self.native

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute of the env, once per entry.

        From the outermost wrapper that has it, else the native env.
        """
        owner = self._owner(attr_name)
        return [getattr(owner, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the env (the outermost wrapper that has it, else the native env)."""
        setattr(self._owner(attr_name), attr_name, deepcopy(value))

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the env once (the outermost wrapper's that has it, else the native
        env's: the B envs are one object) and hand its result to every entry asked for."""
        owner = self._owner(method_name)
        result = getattr(owner, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether the batched env is wrapped by ``wrapper_class``, per entry.

        A Gymnasium vector wrapper such as ResidualNSBVector; a bare native env: False.
        """
        found = any(isinstance(e, wrapper_class) for e in _chain(self.venv)[:-1])
        return [found for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One frame per env (``render()`` of each env of the batch)."""
        frames, chosen = [], self.native.render_env
        try:
            for b in range(self.B):
                self.native.render_env = b
                frames.append(self.native.render())
        finally:
            self.native.render_env = chosen
        return frames


_RESIDUAL_ROBOT_KEYS = ("expert_action", "residual", "applied_action")
_RESIDUAL_TEAM_KEYS = ("null_violation", "projection_broken", "saturated", "n_projection_broken")


def _chain(venv) -> list:
    """The vector wrappers from ``venv`` inwards, then the native env."""
    out = [venv]
    while hasattr(out[-1], "env") and out[-1] is not out[-1].unwrapped:
        out.append(out[-1].env)
    return out


def _residual_of(venv):
    """The ResidualNSBVector in ``venv``'s wrapper chain, or None."""
    from .residual import ResidualNSBVector

    for e in _chain(venv):
        if isinstance(e, ResidualNSBVector):
            return e
    return None
