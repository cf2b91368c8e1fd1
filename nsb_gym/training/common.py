"""Environment construction shared by training and evaluation (needs the ``train`` extra).

A *run spec* is the JSON-able dict saved as ``config.json`` in every run folder; it fully
describes how to rebuild the training environment:

* ``env``: a registered Gymnasium id (``nsb_gym/RigidFormation-v0`` ...);
* ``env_kwargs``: constructor kwargs of the mission (``variant``, ``duration``, ...);
* ``residual``: None (the policy commands the robots directly, "PPO from scratch") or the
  :class:`~nsb_gym.wrappers.ResidualNSB` kwargs (``scale``, ``project``, ``levels``,
  ``saturation``, ``expert_in_obs``);
* ``multiagent``: False (one centralized policy, the Gymnasium id) or True (one policy shared by
  all agents of the PettingZoo env through :class:`~nsb_gym.wrappers.SharedPolicyVecEnv`).
"""

from __future__ import annotations

import json
import os

import gymnasium as gym

__all__ = ["make_gym_env", "make_parallel_env", "make_vec_env", "save_spec", "load_spec",
           "label_of", "VECS"]


def _check_id(env_id: str):
    """``(mission name, module)`` of an nsb_gym id, v0 or revision (a ValueError otherwise)."""
    import nsb_gym  # noqa: F401  (registers the ids)

    from ..envs.registry import resolve

    return resolve(env_id)


def make_gym_env(spec: dict, render_mode=None):
    """The centralized env of a run spec, residual-wrapped if the spec says so."""
    from ..wrappers import ResidualNSB

    _check_id(spec["env"])
    env = gym.make(spec["env"], render_mode=render_mode, **spec.get("env_kwargs", {}))
    if spec.get("residual") is not None:
        env = ResidualNSB(env, **spec["residual"])
    return env


def make_parallel_env(spec: dict, render_mode=None):
    """The PettingZoo env of a run spec, residual-wrapped if the spec says so."""
    from ..wrappers import ResidualNSBParallel

    _, module = _check_id(spec["env"])
    env = module.parallel_env(render_mode=render_mode, **spec.get("env_kwargs", {}))
    if spec.get("residual") is not None:
        env = ResidualNSBParallel(env, **spec["residual"])
    return env


#: vectorizations of :func:`make_vec_env`
VECS = ("batched", "dummy", "subproc")


def make_vec_env(spec: dict, n_envs: int, seed: int, vec: str = "batched", monitor_path=None,
                 num_workers: int = 1):
    """SB3 VecEnv of ``n_envs`` environments, with a VecMonitor.

    ``vec="batched"`` (default): one native batched env of ``n_envs`` environments
    (:class:`~nsb_gym.wrappers.BatchedVecEnv`, residual-wrapped by
    :class:`~nsb_gym.wrappers.ResidualNSBVector` if the spec says so), stepped in one call;
    "dummy" / "subproc": SB3's DummyVecEnv / SubprocVecEnv of single envs. Multi-agent specs give
    ``n_envs * n_robots`` entries (one per robot, shared policy). With "batched", env b is seeded
    ``seed + b``; with "dummy" / "subproc" SB3 seeds entry k with ``seed + k``, so a multi-agent
    copy j is seeded ``seed + j * n_robots`` (the two are not the same seeds). ``num_workers``
    ("batched" only) splits the batched env over worker processes
    (:mod:`nsb_gym.envs.core.workers`; the same results).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    from ..wrappers import BatchedVecEnv, SharedPolicyVecEnv

    if vec not in VECS:
        raise ValueError(f"vec: expected one of {VECS}, got {vec!r}")
    if n_envs < 1:
        raise ValueError(f"n_envs: expected >= 1, got {n_envs}")
    if num_workers != 1 and vec != "batched":
        raise ValueError(f"num_workers: worker processes split the batched env (vec='batched'); "
                         f"got vec={vec!r}")
    if vec == "batched":
        _check_id(spec["env"])
        venv = BatchedVecEnv(spec["env"], policy="shared" if spec.get("multiagent") else "centralized",
                             num_envs=n_envs, residual=spec.get("residual"),
                             num_workers=num_workers, **spec.get("env_kwargs", {}))
        venv.seed(seed)
        return VecMonitor(venv, filename=monitor_path)
    if spec.get("multiagent"):
        if vec != "dummy":
            raise ValueError("vec: the multi-agent adapter steps its copies in-process; use 'dummy'")
        venv = SharedPolicyVecEnv([lambda: make_parallel_env(spec)] * n_envs)
    else:
        fns = [lambda: make_gym_env(spec)] * n_envs
        venv = SubprocVecEnv(fns) if vec == "subproc" else DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, filename=monitor_path)


def variant_of(spec: dict) -> str:
    """The variant a run spec's env runs: its ``env_kwargs["variant"]``, else the id's first
    (default) variant (``thesis`` for the escort, ``open`` for the rigid formation)."""
    v = (spec.get("env_kwargs") or {}).get("variant")
    if v:
        return str(v)
    return _check_id(spec["env"])[1].GymEnv.scenario_cls.config_cls.VARIANTS[0]


def save_spec(folder: str, env: str, env_kwargs: dict | None = None,
              residual: dict | None = None, multiagent: bool = False, **extra) -> dict:
    """Write the run spec ``config.json`` into ``folder`` (created if needed), so that a model
    trained outside ``nsb-gym train`` and saved there as ``model.zip`` can be evaluated
    (:func:`load_spec` reads it back). ``env``: any registered nsb_gym id (checked);
    ``residual``: None (the policy commands the robots) or the residual wrapper's kwargs;
    ``extra``: further JSON-able entries (e.g. ``algo="sac"``). Returns the spec."""
    _check_id(env)
    spec = dict(env=env, env_kwargs=dict(env_kwargs or {}), residual=residual,
                multiagent=bool(multiagent), **extra)
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump(spec, f, indent=2)
    return spec


def load_spec(model_path: str) -> dict:
    """The run spec (``config.json``) beside a saved ``model.zip``."""
    if not os.path.exists(model_path) and not os.path.exists(model_path + ".zip"):
        raise FileNotFoundError(f"{model_path}: model not found")
    folder = os.path.dirname(os.path.abspath(model_path))
    path = os.path.join(folder, "config.json")
    if not os.path.exists(path) and os.path.basename(folder) == "checkpoints":
        path = os.path.join(os.path.dirname(folder), "config.json")  # a checkpoint's run
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no run config beside the model (train with ppo_residual.py)")
    with open(path) as f:
        return json.load(f)


def label_of(spec: dict) -> str:
    """Method label of a trained run: ``ppo_residual_null``, ``ppo_residual_none``, ``ppo_scratch``
    (``_ma`` suffix for shared multi-agent policies)."""
    r = spec.get("residual")
    algo = spec.get("algo", "ppo")
    base = f"{algo}_scratch" if r is None else f"{algo}_residual_{r.get('project', 'null')}"
    return base + ("_ma" if spec.get("multiagent") else "")
