"""Batched evaluation: one method on many seeds in one native batched env (issue 14).

:func:`run_batch` runs the first episode of env b = seed ``seeds[0] + b`` for every b at once and
returns one :class:`~nsb_gym.training.evaluate.Episode` per seed, the same records
:func:`~nsb_gym.training.evaluate.run_episode` makes one seed at a time. Env b of a batch replays
the single env seeded the same way (the batched core's contract, checked by the trajectory
hashes), so both give the same numbers; this one steps all seeds in one NumPy call.
"""

from __future__ import annotations

import numpy as np

__all__ = ["run_batch"]


def _native(spec, n_envs, residual, policy):
    from ..wrappers import BatchedVecEnv

    return BatchedVecEnv(spec["env"], policy=policy, num_envs=n_envs, residual=residual,
                         **spec.get("env_kwargs", {}))


def run_batch(method, spec, seeds, policy=None, progress=None):
    """Episodes of ``method`` on consecutive ``seeds`` (one batched env).

    ``progress``: a description to show a progress bar over the episode's steps (tqdm), or None.

    ``method``: an expert name (``nsb``, ``layered``, ``motor_schema``), ``zero_residual``, or a
    trained model's label with ``policy`` (a ``_ModelPolicy``: its run spec decides the residual
    wrapper and the centralized or shared form; ``spec["env_kwargs"]`` the mission)."""
    from .evaluate import EXPERTS, Episode

    seeds = [int(s) for s in seeds]
    if seeds != list(range(seeds[0], seeds[0] + len(seeds))):
        raise ValueError("run_batch: expected consecutive seeds")
    B = len(seeds)
    if policy is not None:
        residual = policy.spec.get("residual")
        form = "shared" if policy.spec.get("multiagent") else "centralized"
    else:
        residual = (spec.get("residual") or {}) if method == "zero_residual" else None
        form = "centralized"
    if method in EXPERTS:
        residual = None
    bv = _native(spec, B, residual, form)
    venv, native, n = bv.venv, bv.native, bv.n
    obs, info = venv.reset(seed=seeds[0])
    eps = [Episode(method, s) for s in seeds]
    live = np.ones(B, dtype=bool)
    from ..media import progress_bar

    bar = progress_bar(native.config.max_steps, progress, leave=False)
    while live.any():
        bar.update(1)
        if method in EXPERTS:
            a = native.expert_action(method)
        elif method == "zero_residual":
            a = np.zeros((B, 2 * n), np.float32)
        else:
            a = np.asarray(policy.act(bv._entries(obs)), np.float32).reshape(B, 2 * n)
        obs, rew, term, trunc, info = venv.step(a)
        done = term | trunc
        src = info["final_info"] if done.any() else info
        if done.any() and not done.all():  # envs still running report their current step
            src = _merge(info, info["final_info"], done)
        errs = src["task_errors"]
        for b in np.flatnonzero(live):
            ep = eps[b]
            ep.times.append(float(src["sim_time"][b]))
            ep.rewards.append(float(rew[b]))
            ep.errors.append({k: float(v[b]) for k, v in errs.items()})
            ep.success.append(bool(src["success"][b]))
            ep.min_sep.append(float(src["min_separation"][b]))
            ep.collisions = int(src["collisions"][b])
        live &= ~done
    bar.close()
    bv.close()
    return eps


def _merge(now, final, done):
    """Per-env infos: the final ones of the envs that ended (``done``), the current ones else."""
    out = {}
    for k, v in now.items():
        f = final.get(k)
        if isinstance(v, dict) and isinstance(f, dict):
            out[k] = _merge(v, f, done)
        elif isinstance(v, np.ndarray) and isinstance(f, np.ndarray) and v.shape[:1] == done.shape:
            m = done.reshape((-1,) + (1,) * (v.ndim - 1))
            out[k] = np.where(m, f, v)
        else:
            out[k] = v
    return out
