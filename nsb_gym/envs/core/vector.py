"""Native batched Gymnasium environment: ``gym.make_vec("nsb_gym/<Mission>-v0", num_envs=B)``.

:class:`NSBVectorEnv` is a :class:`gymnasium.vector.VectorEnv` over one
:class:`~nsb_gym.envs.core.sim.Sim`: the B environments step in one physics space and
one NumPy call per operation, not B times. Conventions (Gymnasium 1.x):

* ``single_action_space``: ``Box(-1, 1, (2 n,), float32)``, robot i's planar velocity reference at
  ``[2i, 2i+1]`` (as the centralized env); ``action_space`` is its batch, (B, 2 n). Entries of lost
  robots are ignored. NaN, inf or a wrong shape raise ``ValueError``.
* ``single_observation_space``: the centralized env's observation, (n * obs_dim,) float32.
* Autoreset: ``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP`` by default (the
  Gymnasium default): the step after an episode ends resets that environment (its action is
  ignored) and returns its first observation with reward 0 and ``terminated = truncated = False``.
  ``autoreset_mode=AutoresetMode.SAME_STEP`` (a constructor keyword, also through ``make_vec``)
  resets an environment in the step its episode ends: that step returns the new episode's first
  observation, with the last one in ``info["final_obs"]`` and the last infos in
  ``info["final_info"]`` (masks ``_final_obs``, ``_final_info``), as Stable-Baselines3 expects.
* Infos: a dict of arrays, one entry per env (``info["success"][b]``), with the ``_key`` masks of
  Gymnasium's vector infos; ``info["task_errors"]`` is a dict of (B,) arrays and
  ``info["alive"]`` the (B, n) robots in the arena.
* Seeding: ``reset(seed=s)`` seeds env i with ``s + i``, as :class:`gymnasium.vector.SyncVectorEnv`
  does, so env i replays the single env reset with seed ``s + i``; a list gives one seed per env.
* ``expert_action(method)`` (B, 2 n) float32, ``positions`` (B, n, 2), ``alive`` (B, n);
  ``render()`` draws env ``render_env`` (default 0).
* Scripted slots: a mission may carry robots that are not agents (the scenario's ``n_agents``
  < ``n_slots``, e.g. MANET's robot): n counts the agents, and every step the scripted slots
  take the NSB expert's action (``n_slots`` counts every slot).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .sim import Sim
from .config import config_from_kwargs
from .fields import check_reset_options
from .cost import step_costs
from .observe import build_observations_batch, obs_bounds, obs_size, obs_slices
from .replay import ReplayCopy

if TYPE_CHECKING:
    from .scenario import Scenario

__all__ = ["NSBVectorEnv", "RENDER_MODES", "as_real_array", "seeds_of", "check_actions"]

RENDER_MODES = ("human", "rgb_array")


def as_real_array(a, name) -> np.ndarray:
    """``a`` as a float64 array, refusing what NumPy would convert with a loss or an obscure
    error (complex numbers, strings, objects, None) with a ``ValueError`` naming ``name``."""
    if a is None:
        raise ValueError(f"{name}: expected real numbers, got None")
    arr = np.asarray(a)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype} ({a!r:.60})")
    return arr.astype(np.float64, copy=False)


def seeds_of(seed, num_envs: int) -> list:
    """One seed per env: ``seed + i`` for an int ``seed``, ``num_envs`` Nones for None, else the
    list given (as :class:`gymnasium.vector.SyncVectorEnv` seeds its envs)."""
    if seed is None:
        return [None] * num_envs
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        return [int(seed) + i for i in range(num_envs)]
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed: expected an int, None or {num_envs} seeds, got {len(seeds)}")
    return seeds


def check_actions(actions, B: int, n: int, d: int) -> np.ndarray:
    """The actions (B, d n) or (B, n, d) of a batched env as a float64 (B, n, d) array; a wrong
    shape, NaN or inf raise ``ValueError`` (naming the envs)."""
    a = as_real_array(actions, "actions")
    if a.shape != (B, d * n):
        if a.shape == (B, n, d):
            a = a.reshape(B, d * n)
        else:
            raise ValueError(f"actions: expected shape ({B}, {d * n}) ({d} per robot and env), "
                             f"got {a.shape}")
    if not np.isfinite(a).all():
        bad = sorted(set(np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()))
        raise ValueError(f"actions: contain NaN or inf (envs {bad})")
    return a.reshape(B, n, d)


class NSBVectorEnv(ReplayCopy, VectorEnv):
    """B environments of one NSB mission, batched (see the module docstring).

    Args:
        num_envs: B.
        render_mode: None, "rgb_array" or "human" (env ``render_env`` is drawn).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP``.
        shard_size: environments per Pymunk space (None: the world's default,
            :data:`~nsb_gym.envs.core.world.SHARD_SIZE`); results do not depend on it.
        num_workers: worker processes the batch is split over (default 1: this process; see
            :mod:`nsb_gym.envs.core.workers`); results do not depend on it.
        first_env: this batch is envs ``first_env``, ... of a larger one (a worker's share): its
            physics layout is theirs, so that its floats are too (default 0).
        **kwargs: the mission config (as for the single envs).
    """

    scenario_cls: type[Scenario] | None = None  # set by each mission's module

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 10,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __new__(cls, *args, num_workers: int = 1, **kwargs):
        """``num_workers > 1``: a :class:`~nsb_gym.envs.core.workers.WorkerVectorEnv` of this
        mission instead (the batch split over worker processes)."""
        if isinstance(num_workers, (int, np.integer)) and not isinstance(num_workers, bool) \
                and num_workers == 1:
            return super().__new__(cls)
        from .workers import WorkerVectorEnv

        return WorkerVectorEnv(cls, *args, num_workers=num_workers, **kwargs)  # type: ignore[misc]

    def __init__(self, num_envs: int = 1, render_mode=None, autoreset_mode=AutoresetMode.NEXT_STEP,
                 shard_size: int | None = None, num_workers: int = 1, first_env: int = 0,
                 **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {RENDER_MODES} or None, got {render_mode!r}")
        autoreset_mode = AutoresetMode(autoreset_mode) if isinstance(autoreset_mode, str) \
            else autoreset_mode
        if autoreset_mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode: expected AutoresetMode.NEXT_STEP or SAME_STEP, got "
                             f"{autoreset_mode!r}")
        self.autoreset_mode = autoreset_mode
        sc = self.scenario_cls
        if sc is None:
            raise TypeError(f"{type(self).__name__}: no scenario_cls (each mission sets its own)")
        self.config = config_from_kwargs(sc.config_cls, kwargs, sc.variant_defaults)
        self.num_envs = int(num_envs)
        self.scenario = sc(self.config, self.num_envs)
        self.shard_size, self.first_env = shard_size, first_env
        self.sim = Sim(self.scenario, shard_size=shard_size, first_env=first_env)
        #: agents per env (the first slots); ``n_slots`` counts the scripted slots too
        self.n_robots = n = self.scenario.n_agents
        self.n_slots = self.scenario.n_slots
        self.obs_dim = obs_size(self.config, self.scenario.n_features)
        self.render_mode = render_mode
        self.render_env = 0
        self._renderer = None
        self.metadata = dict(type(self).metadata, render_fps=round(1.0 / self.config.dt),
                             autoreset_mode=autoreset_mode)
        self.action_dim = a = self.sim.embodiment.action_dim
        self.single_action_space = spaces.Box(-1.0, 1.0, (a * n,), np.float32)
        #: per-entry bounds (obs_dim,) of one agent's observation (:func:`obs_bounds`)
        self.obs_low, self.obs_high = obs_bounds(self.config, self.scenario)
        self.single_observation_space = spaces.Box(np.tile(self.obs_low, n),
                                                   np.tile(self.obs_high, n), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False
        #: callables ``hook(done)`` run with SAME_STEP autoreset just before the envs ``done``
        #: (B,) bool are reset, while their final state is still in ``sim`` (wrappers read it)
        self.autoreset_hooks: list[Callable[[np.ndarray], None]] = []

    # ------------------------------------------------------------------ typed state
    @property
    def positions(self) -> np.ndarray:
        """(B, n, 2) true positions m of the agents (lost robots' slots: their last position)."""
        return self.sim.true_positions[:, :self.n_robots].copy()

    @property
    def headings(self) -> np.ndarray:
        """(B, n) true headings rad of the agents."""
        return self.sim.true_headings[:, :self.n_robots].copy()

    @property
    def velocities(self) -> np.ndarray:
        """(B, n, 2) true velocities m/s of the agents."""
        return self.sim.velocities[:, :self.n_robots].copy()

    @property
    def alive(self) -> np.ndarray:
        """(B, n) bool, agents in the arena."""
        return self.sim.alive[:, :self.n_robots].copy()

    @property
    def sim_time(self) -> np.ndarray:
        """(B,) simulated time of each env, s."""
        return self.sim.time.copy()

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.config.dt

    @property
    def obs_slices(self) -> dict:
        """Named slices of one agent's observation, e.g.
        ``obs[..., env.obs_slices["barycenter_error"]]`` (:func:`.observe.obs_slices`)."""
        return obs_slices(self.config, self.scenario.feature_names)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed=None, options=None):
        """Reset every environment; env i seeded with ``seed + i`` (see the module docstring)."""
        check_reset_options(options)
        seeds = seeds_of(seed, self.num_envs)
        rngs = [seeding.np_random(s)[0] if (s is not None or not self._started) else r
                for s, r in zip(seeds, self.sim.rngs)]
        self._record_reset(rngs, options)
        self.sim.reset(rngs)
        self._started = True
        self._autoreset[:] = False
        return self._obs(), self._info()

    def reset_done(self):
        """Reset now the envs whose episode ended on the last ``step`` (with ``NEXT_STEP``
        autoreset, their pending reset; the others are untouched), as frameworks that reset
        ended envs themselves expect (TorchRL's ``"_reset"`` mask). Returns ``(obs, info)`` of
        all B envs; the next ``step`` steps every env. Part of the replay record (copies stay
        exact)."""
        if not self._started:
            raise RuntimeError("reset_done() called before reset()")
        if self.autoreset_mode != AutoresetMode.NEXT_STEP:
            raise RuntimeError("reset_done(): only with AutoresetMode.NEXT_STEP (SAME_STEP resets "
                               "ended envs within step())")
        done = self._autoreset
        if done.any():
            if self._record is not None:
                self._record["actions"].append(None)  # replayed as reset_done()
            self.sim.reset(envs=done)
            self._autoreset = np.zeros(self.num_envs, dtype=bool)
        return self._obs(), self._info()

    def _slot_actions(self, a: np.ndarray) -> np.ndarray:
        """The agents' actions (B, n, d) completed with the scripted slots' NSB expert actions
        (B, n_slots, d) (the scenario's ``n_agents`` < ``n_slots``); else ``a``."""
        if self.n_slots == self.n_robots:
            return a
        full = self.sim.expert_actions("nsb")  # a copy
        full[:, :self.n_robots] = a
        return full

    def step(self, actions):
        """Step every environment; those whose episode ended last step are reset instead."""
        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = check_actions(actions, self.num_envs, self.n_robots, self.action_dim)
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            return self._step_same(a)
        reset = self._autoreset
        stepping = ~reset
        m = self.sim.step(self._slot_actions(a), envs=stepping)
        self._record_step(a)
        if reset.any():
            self.sim.reset(envs=reset)
            m = self.sim.metrics
        rew = np.where(reset, 0.0, self.scenario.reward(m))
        term = np.asarray(self.scenario.terminated(m), dtype=bool) & stepping
        trunc = self.sim.truncated & stepping
        self._autoreset = term | trunc
        if self.render_mode == "human":
            self.render()
        info = self._info()
        for k in [k for k in info if k == "agent_rewards" or k.startswith("cost")]:
            info[k][reset] = 0.0  # no step was taken: like the reward, nothing to pay
        return self._obs(), rew, term, trunc, info

    def _step_same(self, a):
        m = self.sim.step(self._slot_actions(a))
        self._record_step(a)
        rew = np.asarray(self.scenario.reward(m), dtype=np.float64)
        term = np.asarray(self.scenario.terminated(m), dtype=bool)
        trunc = self.sim.truncated.copy()
        done = term | trunc
        obs, info = self._obs(), self._info()
        if done.any():
            final_obs, final_info = obs, info
            for hook in self.autoreset_hooks:
                hook(done)
            self.sim.reset(envs=done)
            obs, info = self._obs(), self._info()
            for k in [k for k in final_info if k.startswith("_")]:
                final_info[k] = done.copy()  # Gymnasium's masks: the envs that ended
            info["final_obs"] = final_obs
            info["_final_obs"] = done.copy()
            info["final_info"] = final_info
            info["_final_info"] = done.copy()
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, info

    def expert_action(self, method: str = "nsb") -> np.ndarray:
        """Expert actions (B, 2 n) float32 of ``method`` ("nsb", "layered", "motor_schema")."""
        if not self._started:
            raise RuntimeError("expert_action() called before reset()")
        a = self.sim.expert_actions(method)[:, :self.n_robots]
        return a.reshape(self.num_envs, -1).astype(np.float32)

    # ------------------------------------------------------------------ pieces
    def _obs(self) -> np.ndarray:
        sim = self.sim
        feats = self.scenario.agent_features(sim.snap)
        expert = sim.expert_actions("nsb") if self.config.expert_in_obs else None
        obs = build_observations_batch(sim, feats, expert)[:, :self.n_robots]
        return obs.reshape(self.num_envs, -1)

    def _info(self) -> dict:
        m = self.sim.metrics
        info = {
            "task_errors": {k: np.asarray(v, dtype=np.float64) for k, v in m.errors.items()},
            "collisions": m.collisions.astype(np.int64),
            "new_contacts": np.asarray(m.new_contacts, dtype=np.int64),
            "min_separation": m.min_separation.astype(np.float64),
            "success": m.success.astype(bool),
            "sim_time": m.time.astype(np.float64),
            "n_active": self.alive.sum(axis=1).astype(np.int64),
            "alive": self.alive,
        }
        info.update(self.sim.embodiment.info())
        info.update(self.scenario.info(self.sim))
        info.update(step_costs(info["new_contacts"], m.errors.get("obstacle", np.zeros(self.num_envs)),
                               info.get("connected")))
        per = self.scenario.agent_rewards(m, self.sim.snap)
        if per is not None:  # agent_reward: (B, n) per-agent rewards of this step
            info["agent_rewards"] = per[:, :self.n_robots]
        for k in list(info):
            info["_" + k] = np.ones(self.num_envs, dtype=bool)
        return info

    def render(self):
        """Render env ``render_env``: an (H, W, 3) uint8 frame ("rgb_array") or a window; None
        (with Gymnasium's warning) if the env was made without a ``render_mode``."""
        if self.render_mode is None:
            logger.warn("render() without a render_mode returns None: make the env with "
                            'render_mode="rgb_array" (frames) or "human" (a window)')
            return None
        if not self._started:
            raise RuntimeError("render() called before reset()")
        if self._renderer is None:
            from .render import Renderer

            self._renderer = Renderer(self.scenario.arena(), human=self.render_mode == "human",
                                      fps=round(1.0 / self.config.dt),
                                      north_up=getattr(self.scenario, "north_up", False))
        return self._renderer.draw(self.sim, self.scenario, self.render_env)

    def close_extras(self, **kwargs):
        """Close the render window, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # copy / pickle: by replay of the episode (nsb_gym.envs.core.replay)
    def _init_kwargs(self) -> dict:
        return dict(dataclasses.asdict(self.config), num_envs=self.num_envs,
                    render_mode=self.render_mode, autoreset_mode=self.autoreset_mode,
                    shard_size=self.shard_size, first_env=self.first_env)

    def _replay(self, record) -> None:
        self.sim.rngs = [self._generator(st) for st in record["rng"]]
        self._started = True
        self.reset(options=record["options"])
        for a in record["actions"]:
            if a is None:
                self.reset_done()
            else:
                self.step(a)
