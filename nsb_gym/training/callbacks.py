"""Evaluation during training on whole episodes of fixed seeds (issue 15, item 1).

SB3's ``EvalCallback`` counts the entries of its VecEnv as episodes. With one policy shared by
the robots, the entries are robots, so "2 episodes" were two robots of one episode (a ``+/- 0.00``
log, and a best model chosen on one episode). :class:`EpisodeEval` instead runs the current
policy, deterministic, on ``n`` whole episodes of the fixed seeds ``seed .. seed + n - 1`` in one
batched env (:func:`~nsb_gym.training.batch_eval.run_batch`), for every run form (centralized or
shared, residual or not). It writes SB3's ``evaluations.npz`` layout (``timesteps``,
``results`` (evaluations, episodes), ``ep_lengths``), logs ``eval/mean_reward``,
``eval/std_reward`` and ``eval/episodes``, and saves ``best_model.zip`` with its normalization
statistics.
"""

from __future__ import annotations

import os

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["EpisodeEval", "LivePolicy", "episode_returns"]


class LivePolicy:
    """The model being trained, as the policy interface of the batched evaluation: its run
    ``spec``, and ``act(obs)`` normalized with the training VecNormalize's current statistics."""

    def __init__(self, model, spec, norm=None):
        self.model, self.spec, self.norm = model, spec, norm

    def act(self, obs):
        obs = np.asarray(obs, np.float32)
        if self.norm is not None:
            obs = self.norm.normalize_obs(obs).astype(np.float32)
        a, _ = self.model.predict(obs, deterministic=True)
        return a


def episode_returns(method, spec, seeds, policy=None, progress=None):
    """(returns, lengths) of whole episodes of ``method`` on ``seeds`` (batched; ``progress``: a
    progress bar's description, or None)."""
    from .batch_eval import run_batch

    eps = run_batch(method, spec, seeds, policy=policy, progress=progress)
    return (np.array([float(np.sum(e.rewards)) for e in eps]),
            np.array([len(e.rewards) for e in eps]))


class EpisodeEval(BaseCallback):
    """Every ``eval_freq`` callback calls (vector steps), evaluate the current policy on
    ``n_episodes`` whole episodes of seeds ``seed ..`` (see the module docstring)."""

    def __init__(self, spec, seed, n_episodes, eval_freq, folder, norm=None, verbose=0,
                 reference=None):
        super().__init__(verbose)
        #: the zero residual's (= NSB expert's) mean return on the same seeds, printed beside
        #: each evaluation when ``verbose`` (None: not known)
        self.reference = reference
        if n_episodes < 1:
            raise ValueError(f"eval episodes: expected >= 1, got {n_episodes}")
        self.spec, self.seeds = spec, list(range(seed, seed + n_episodes))
        self.eval_freq, self.folder, self.norm = max(1, int(eval_freq)), folder, norm
        self.best = -np.inf
        self.timesteps, self.results, self.lengths = [], [], []

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq:
            return True
        ret, length = episode_returns("policy", self.spec, self.seeds,
                                      LivePolicy(self.model, self.spec, self.norm))
        self.timesteps.append(self.num_timesteps)
        self.results.append(ret)
        self.lengths.append(length)
        os.makedirs(self.folder, exist_ok=True)
        np.savez(os.path.join(self.folder, "evaluations.npz"), timesteps=np.array(self.timesteps),
                 results=np.array(self.results), ep_lengths=np.array(self.lengths))
        mean = float(ret.mean())
        self.logger.record("eval/mean_reward", mean)
        self.logger.record("eval/std_reward", float(ret.std()))
        self.logger.record("eval/episodes", len(ret))
        improved = mean > self.best
        if self.verbose:
            ref = "" if self.reference is None else f"; NSB expert {self.reference:.2f}"
            print(f"eval at {self.num_timesteps:,} steps: return {mean:.2f} +/- "
                  f"{float(ret.std()):.2f} over {len(ret)} episode{'s' * (len(ret) != 1)} "
                  f"(seeds {self.seeds[0]}.."
                  f"{self.seeds[-1]}; best {max(mean, self.best):.2f}{ref})"
                  + (", saved best_model.zip" if improved else ""), flush=True)
        if improved:
            self.best = mean
            self.model.save(os.path.join(self.folder, "best_model.zip"))
            if self.norm is not None:
                self.norm.save(os.path.join(self.folder, "vecnormalize.pkl"))
        return True
