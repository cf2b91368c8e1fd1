"""TorchRL (and BenchMARL) adapters: flat infos, the PettingZoo envs, and the native batched env.

TorchRL's ``PettingZooWrapper`` turns every ``info`` entry into a tensor spec, so nested dicts
(``info["task_errors"]``) fail (``Could not infer dtype of dict``). Here:

* :func:`flatten_info` / :class:`FlatInfoParallel`: the same infos with nested dicts flattened to
  ``"task_errors/<task>"`` keys (nothing is lost; :func:`unflatten_info` inverts it) and every
  value a number or an array;
* :func:`make_torchrl_env`: a mission's PettingZoo parallel env, flattened, in TorchRL's
  ``PettingZooWrapper`` (one group ``"robot"`` of all agents; a lost robot stays an agent with
  ``("robot", "info", "alive")`` false: TorchRL cannot take ``remove_failed``'s new agents);
* :class:`NSBTorchRLEnv`: the native batched env (B environments per NumPy call) as a TorchRL
  ``EnvBase`` with ``batch_size=[B]`` and one agent group, the way TorchRL wires VMAS:
  ``("agents", "observation")`` (B, n, k), ``("agents", "action")`` (B, n, d),
  ``("agents", "reward")`` (B, n, 1) (the team reward, or the per-agent rewards with
  ``agent_reward=True``), ``("agents", "alive")``, ``done`` / ``terminated`` / ``truncated``
  (B, 1), and the env's per-env numeric infos (flattened, e.g. ``("info", "task_errors/barycenter")``,
  ``("info", "cost")``) as (B,) float64. Partial resets (TorchRL's ``"_reset"`` mask) reset the
  envs that ended (:meth:`~nsb_gym.envs.core.vector.NSBVectorEnv.reset_done`).

Needs the ``torchrl`` extra (``pip install nsb-gym[torchrl]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._extras import require

require("torchrl", "nsb_gym.wrappers.torchrl")

import torch  # noqa: E402
from pettingzoo.utils.wrappers import BaseParallelWrapper  # noqa: E402
from tensordict import TensorDict, TensorDictBase  # noqa: E402
from torchrl.data import Bounded, Categorical, Composite, Unbounded  # noqa: E402
from torchrl.envs import EnvBase  # noqa: E402

__all__ = ["flatten_info", "unflatten_info", "FlatInfoParallel", "make_torchrl_env",
           "NSBTorchRLEnv", "SEP"]

#: separator of flattened info keys: ``info["task_errors"]["barycenter"]`` is
#: ``flat["task_errors/barycenter"]``
SEP = "/"


def flatten_info(info: dict, prefix: str = "") -> dict:
    """``info`` with nested dicts flattened to ``"outer/inner"`` keys; values unchanged."""
    out: dict = {}
    for k, v in info.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten_info(v, key + SEP))
        else:
            out[key] = v
    return out


def unflatten_info(flat: dict) -> dict:
    """The inverse of :func:`flatten_info`."""
    out: dict = {}
    for key, v in flat.items():
        *outer, last = key.split(SEP)
        d = out
        for part in outer:
            d = d.setdefault(part, {})
        d[last] = v
    return out


class FlatInfoParallel(BaseParallelWrapper):
    """A PettingZoo parallel env whose per-agent infos are :func:`flatten_info`-ed."""

    def reset(self, seed=None, options=None):
        """Reset; the infos flattened."""
        obs, infos = self.env.reset(seed=seed, options=options)
        return obs, {a: flatten_info(i) for a, i in infos.items()}

    def step(self, actions):
        """Step; the infos flattened."""
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, rew, term, trunc, {a: flatten_info(i) for a, i in infos.items()}


def _mission_module(mission: str):
    """``(mission name, module)`` of a mission name or an nsb_gym Gymnasium id.

    A name gives its v0 module, an id (v0 or a revision, ``"nsb_gym/RigidFormation-v1"``) its own.
    """
    from ..envs.registry import load, resolve

    if "/" in mission:
        return resolve(mission)
    return mission, load(mission)


def make_torchrl_env(mission: str, group: str = "robot", seed: int | None = None, **kwargs):
    """Mission ``mission``'s PettingZoo parallel env in TorchRL's ``PettingZooWrapper``.

    Args:
        mission: a name of :data:`nsb_gym.envs.registry.MISSIONS` (its v0 env) or an nsb_gym
            Gymnasium id (``"nsb_gym/Escort-v2"``: that revision).
        group: the name of the one agent group.
        seed: TorchRL's seed of the env.
        **kwargs: the mission config (``variant``, ``duration``, ...).
    """
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    if kwargs.get("remove_failed"):
        raise ValueError("make_torchrl_env: remove_failed=True is not supported: TorchRL's "
                         "PettingZooWrapper needs every possible agent at reset, and a robot that "
                         "comes back joins as a new agent; use the default (fixed agents, "
                         "info['alive'] false while a robot is lost)")
    pz = FlatInfoParallel(_mission_module(mission)[1].parallel_env(**kwargs))
    return PettingZooWrapper(pz, group_map={group: list(pz.possible_agents)}, use_mask=True,
                             seed=seed)


def _leaf_infos(info: dict) -> dict:
    """The (B,)-shaped numeric entries of a batched info, flattened (masks dropped)."""
    out = {}
    for k, v in flatten_info(info).items():
        if k.startswith("_") or k.startswith("final_"):
            continue
        a = np.asarray(v)
        if a.dtype.kind in "biuf" and a.ndim == 1:
            out[k] = a
    return out


class NSBTorchRLEnv(EnvBase):
    """The native batched env of a mission as a TorchRL ``EnvBase`` (see the module docstring).

    Args:
        mission: a name of :data:`nsb_gym.envs.registry.MISSIONS` (its v0 env) or an nsb_gym
            Gymnasium id (``"nsb_gym/RigidFormation-v1"``: that revision).
        num_envs: B, the environments stepped per call.
        group: the agent group's name (``"agents"``, as in TorchRL's VMAS wrapper).
        seed: the first env's seed (env i gets ``seed + i``), None for fresh entropy.
        device: torch device of the tensors (the simulation itself runs in NumPy on the CPU).
        **kwargs: the mission config.
    """

    batch_locked = True

    def __init__(self, mission: str, num_envs: int = 1, group: str = "agents",
                 seed: int | None = None, device="cpu", **kwargs):
        name, module = _mission_module(mission)
        self.venv = module.VectorEnv(num_envs=num_envs, **kwargs)
        self.mission, self.group = name, group
        self.n_agents = self.venv.n_robots
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self._seed0 = seed
        self._reset_once = False
        _, info = self.venv.reset(seed=0)  # to read the infos' layout; seeded again in _reset
        self._info_keys = sorted(_leaf_infos(info))
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self):
        B, n = self.batch_size[0], self.n_agents
        k = self.venv.single_observation_space.shape[0] // n
        d = self.venv.single_action_space.shape[0] // n
        g, dev = self.group, self.device
        self.observation_spec = Composite(
            {g: Composite({"observation": Unbounded((B, n, k), dtype=torch.float32, device=dev),
                           "alive": Categorical(2, (B, n, 1), dtype=torch.bool, device=dev)},
                          shape=(B, n)),
             "info": Composite({key: Unbounded((B,), dtype=torch.float64, device=dev)
                                for key in self._info_keys}, shape=(B,))},
            shape=(B,))
        self.action_spec = Composite(
            {g: Composite({"action": Bounded(-1.0, 1.0, (B, n, d), dtype=torch.float32,
                                             device=dev)}, shape=(B, n))}, shape=(B,))
        self.reward_spec = Composite(
            {g: Composite({"reward": Unbounded((B, n, 1), dtype=torch.float32, device=dev)},
                          shape=(B, n))}, shape=(B,))
        self.done_spec = Composite(
            {key: Categorical(2, (B, 1), dtype=torch.bool, device=dev)
             for key in ("done", "terminated", "truncated")}, shape=(B,))

    # ------------------------------------------------------------------ conversion
    def _td(self, obs, info, reward=None, term=None, trunc=None) -> TensorDict:
        B, n = self.batch_size[0], self.n_agents
        g, dev = self.group, self.device
        alive = np.asarray(info["alive"], dtype=bool)[:, :n, None]
        leaves = _leaf_infos(info)
        out: dict[str, Any]  # the TensorDict's nested entries
        out = {g: {"observation": torch.as_tensor(np.asarray(obs, np.float32).reshape(B, n, -1),
                                                  device=dev),
                   "alive": torch.as_tensor(alive, device=dev)},
               "info": {key: torch.as_tensor(np.asarray(leaves[key], np.float64), device=dev)
                        for key in self._info_keys}}
        if reward is not None:
            per = info.get("agent_rewards")
            r = np.asarray(per, np.float32) if per is not None else \
                np.repeat(np.asarray(reward, np.float32)[:, None], n, axis=1)
            out[g]["reward"] = torch.as_tensor(r[..., None], device=dev)
            term_t = torch.as_tensor(np.asarray(term, bool)[:, None], device=dev)
            trunc_t = torch.as_tensor(np.asarray(trunc, bool)[:, None], device=dev)
            out.update(terminated=term_t, truncated=trunc_t, done=term_t | trunc_t)
        else:
            z = torch.zeros((B, 1), dtype=torch.bool, device=dev)
            out.update(terminated=z, truncated=z.clone(), done=z.clone())
        td = TensorDict(out, batch_size=self.batch_size, device=dev)
        td.get(g).batch_size = torch.Size([B, n])
        return td

    # ------------------------------------------------------------------ EnvBase hooks
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(-1).cpu().numpy().astype(bool)
        if mask is None or not self._reset_once or mask.all():
            obs, info = self.venv.reset(seed=self._seed0 if not self._reset_once else None)
            self._reset_once = True
        else:
            ended = self.venv._autoreset
            if (mask & ~ended).any():
                raise ValueError(f"_reset: can reset all envs or those that ended; envs "
                                 f"{np.flatnonzero(mask & ~ended).tolist()} are running")
            obs, info = self.venv.reset_done()
        return self._td(obs, info)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get((self.group, "action")).detach().cpu().numpy()
        obs, rew, term, trunc, info = self.venv.step(a.reshape(self.batch_size[0], -1))
        return self._td(obs, info, rew, term, trunc)

    def _set_seed(self, seed: int | None) -> None:
        self._seed0 = seed
        self._reset_once = False
