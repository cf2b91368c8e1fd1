"""Expert datasets: scripted-expert trajectories of a mission as a Minari dataset (issue 15).

:func:`record_dataset` wraps the centralized Gymnasium env of a mission (one flat action for all
robots) in :class:`minari.DataCollector`, runs ``episodes`` whole episodes of the ``method``
expert (``"nsb"``, ``"layered"``, ``"motor_schema"``), episode ``i`` reset with seed
``seed + i``, and writes the dataset with ``collector.create_dataset``. Needs the ``data`` extra
(``pip install 'nsb-gym[data]'``).

What the dataset holds:

* ``observations`` (``T + 1`` per episode), ``actions``, ``rewards``, ``terminations``,
  ``truncations`` of every step; the per-episode reset seed (Minari's episode metadata, read it
  with :func:`episode_seeds`);
* ``infos``: ``task_errors`` (a flat dict of float task errors, the env's
  ``info["task_errors"]``) and the scalar entries of the env's info (``min_separation``,
  ``collisions``, ``success``, ``sim_time``, ...), one entry per observation. Array-valued
  mission diagnostics (vessel forces, the MANET chain) are not recorded;
* metadata: ``algorithm_name`` (``"nsb_gym/<method>"``), a ``description`` naming the mission,
  variant, method and seeds, ``requirements`` (this nsb-gym version), the env spec (so that
  ``minari.load_dataset(id).recover_environment()`` rebuilds the same env with the same kwargs,
  also as ``eval_env``) and an ``nsb_gym`` entry ``{mission, env_id, variant, method, seeds,
  env_kwargs}``.

Minari keeps datasets under ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``); the
``path`` argument sets that directory for the call only (and :func:`load` reads from it).
"""

from __future__ import annotations

import contextlib
import os
import warnings
from typing import Any

import numpy as np

from .._extras import require
from ..controllers import METHODS
from ..envs.registry import GYM_IDS, MISSIONS, REVISIONS, latest_id

__all__ = ["record_dataset", "default_dataset_id", "load", "episode_seeds", "datasets_path",
           "resolve_env_id"]


def resolve_env_id(env: str) -> str:
    """A mission name (``escort``: its newest revision's id, ``nsb_gym/Escort-v2``) or an
    nsb_gym Gymnasium id (kept) -> the Gymnasium id."""
    if env in MISSIONS:
        return latest_id(env)
    if env in GYM_IDS or env in REVISIONS:
        return env
    raise ValueError(f"env: unknown mission or id {env!r}; expected a mission "
                     f"({', '.join(sorted(MISSIONS))}) or an id ({', '.join(sorted(GYM_IDS))})")


def default_dataset_id(mission: str, variant: str, method: str, version: int = 0) -> str:
    """``nsb_gym/<mission>/<variant>-<method>-v<version>``."""
    return f"nsb_gym/{mission}/{variant}-{method}-v{version}"


@contextlib.contextmanager
def datasets_path(path=None):
    """Within the block, Minari reads and writes datasets under ``path`` (its
    ``MINARI_DATASETS_PATH``); ``None`` leaves Minari's own setting alone."""
    if path is None:
        yield
        return
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = os.path.abspath(os.fspath(path))
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _check_dataset_id(dataset_id) -> None:
    """A clear error for an id Minari would reject only after the episodes are run."""
    from minari.dataset.minari_dataset import DATASET_ID_RE

    m = DATASET_ID_RE.fullmatch(dataset_id) if isinstance(dataset_id, str) else None
    if m is None or m.group("version") is None:
        raise ValueError(f"dataset_id: {dataset_id!r} is not a Minari id; expected "
                         "'(namespace/)name-v<version>', e.g. 'nsb_gym/escort/thesis-nsb-v0'")


def _is_scalar(v) -> bool:
    return isinstance(v, (bool, int, float, np.bool_, np.integer, np.floating))


def _step_callback_cls():
    from minari import StepDataCallback

    class TaskErrorInfo(StepDataCallback):
        """Infos of a fixed structure per episode: ``task_errors`` (flat dict of floats) and the
        scalar info entries, with the keys of the episode's reset info (a key missing later is
        NaN / False, one that appears later is dropped), as Minari stacks infos per key."""

        keys = task_keys = None

        def __call__(self, env, obs, info, action=None, rew=None, terminated=None,
                     truncated=None):
            data = super().__call__(env, obs=obs, info=info, action=action, rew=rew,
                                    terminated=terminated, truncated=truncated)
            errors = info.get("task_errors", {})
            if action is None:  # a reset: this episode's structure
                self.task_keys = list(errors)
                self.keys = {k: type(v) for k, v in info.items()
                             if k != "task_errors" and _is_scalar(v)}
            out = {"task_errors": {k: float(errors.get(k, np.nan)) for k in self.task_keys}}
            for k, t in self.keys.items():
                v = info.get(k)
                if issubclass(t, (bool, np.bool_)):
                    out[k] = bool(v) if v is not None else False
                elif issubclass(t, (int, np.integer)):
                    out[k] = int(v) if v is not None else -1
                else:
                    out[k] = float(v) if v is not None else np.nan
            data["info"] = out
            return data

    return TaskErrorInfo


def record_dataset(env_id: str, episodes: int, variant: str | None = None, method: str = "nsb",
                   seed: int = 0, dataset_id: str | None = None, path=None,
                   env_kwargs: dict | None = None, author: str | None = None,
                   author_email: str | None = None, code_permalink: str | None = None,
                   progress: bool = False):
    """Record ``episodes`` whole episodes of the ``method`` expert on ``env_id`` as a Minari
    dataset; returns the :class:`minari.MinariDataset`.

    Args:
        env_id: an nsb_gym Gymnasium id (``nsb_gym/RigidFormation-v0``) or a mission name (its
            newest revision, ``nsb_gym/RigidFormation-v1``).
        episodes: number of episodes (>= 1); episode ``i`` is reset with seed ``seed + i``.
        variant: the mission variant (default: the mission's first).
        method: the expert, one of ``nsb``, ``layered``, ``motor_schema``.
        seed: seed of the first episode.
        dataset_id: Minari id ``(namespace/)name-v<version>``; default
            :func:`default_dataset_id` (``nsb_gym/<mission>/<variant>-<method>-v0``).
        path: the datasets directory (Minari's ``MINARI_DATASETS_PATH``; default: Minari's).
        env_kwargs: further env kwargs (e.g. ``duration=`` for shorter episodes); they are part
            of the recorded env spec.
        author: optional Minari metadata (name of the author).
        author_email: optional Minari metadata.
        code_permalink: optional Minari metadata (link to the code that made the dataset).
        progress: print one line per episode.
    """
    require("data", "record_dataset")
    import gymnasium as gym
    import minari

    import nsb_gym  # noqa: F401  (registers the ids)

    from .. import __version__

    gid = resolve_env_id(env_id)
    revision = int(gid.rsplit("-v", 1)[1])  # a later revision (Escort-v1) records as version 1
    mission = GYM_IDS[gid.rsplit("-v", 1)[0] + "-v0"]
    if method not in METHODS:
        raise ValueError(f"method: unknown expert method {method!r}; expected one of {METHODS}")
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes: expected an integer >= 1, got {episodes!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    kwargs = dict(env_kwargs or {})
    if variant is not None:
        kwargs["variant"] = variant
    seeds = [int(seed) + i for i in range(int(episodes))]
    with datasets_path(path):
        env = gym.make(gid, **kwargs)
        core: Any = env.unwrapped  # the mission env (its config, its expert)
        variant = core.config.variant
        if dataset_id is None:
            dataset_id = default_dataset_id(mission, variant, method, version=revision)
        _check_dataset_id(dataset_id)
        from minari.storage import get_dataset_path

        if os.path.exists(get_dataset_path(dataset_id)):  # before any episode is run
            env.close()
            raise FileExistsError(f"dataset {dataset_id!r} already exists at "
                                  f"{get_dataset_path(dataset_id)}; choose another id or version")
        collector = minari.DataCollector(env, step_data_callback=_step_callback_cls(),
                                         record_infos=True)
        try:
            for i, s in enumerate(seeds):
                collector.reset(seed=s)
                done, ret, steps = False, 0.0, 0
                while not done:
                    a = core.expert_action(method)
                    _, r, term, trunc, _ = collector.step(a)
                    done, ret, steps = term or trunc, ret + float(r), steps + 1
                if progress:
                    print(f"episode {i + 1}/{len(seeds)} seed {s}: {steps} steps, "
                          f"return {ret:.4g}", flush=True)
            description = (f"nsb_gym {mission} (variant {variant!r}), {method} expert on "
                           f"{gid}, {len(seeds)} episodes, episode i reset with seed "
                           f"{seeds[0]} + i; env kwargs {kwargs}")
            with warnings.catch_warnings():  # Minari nags about every optional field left out
                warnings.filterwarnings("ignore", message=r"`\w+` is set to None")
                dataset = collector.create_dataset(
                    dataset_id=dataset_id, eval_env=env.spec, algorithm_name=f"nsb_gym/{method}",
                    author=author, author_email=author_email, code_permalink=code_permalink,
                    description=description, requirements=[f"nsb-gym=={__version__}"])
            dataset.storage.update_metadata({"nsb_gym": {
                "mission": mission, "env_id": gid, "variant": variant, "method": method,
                "seeds": seeds, "env_kwargs": {k: v for k, v in kwargs.items()}}})
        finally:
            collector.close()
    return dataset


def load(dataset_id: str, path=None):
    """:func:`minari.load_dataset` of ``dataset_id`` under ``path`` (default: Minari's
    datasets directory)."""
    require("data", "loading a dataset")
    import minari

    with datasets_path(path):
        return minari.load_dataset(dataset_id)


def episode_seeds(dataset) -> list:
    """The reset seed of every episode of ``dataset`` (Minari's episode metadata)."""
    return [m.get("seed") for m in dataset.storage.get_episode_metadata(dataset.episode_indices)]
