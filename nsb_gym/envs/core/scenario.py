"""The hook surface of a batched mission: B environments of one mission, one object.

A mission is a :class:`Scenario` subclass plus a frozen config dataclass. Every hook sees
the whole batch: a :class:`~nsb_gym.envs.core.sim.Snapshot` with (B, n, ...) arrays
and ``alive`` (B, n), and returns (B, ...) arrays. Missions reach the world only through the sim
API of :class:`~nsb_gym.envs.core.sim.Sim` (``remove_robot``, ``restore_robot``,
``push_ball``, ``refresh``, ``time``, ``snap``); the renderer, the demo, the envs and the
wrappers read only the hooks declared here.

Hooks:

* ``layout()``: the static world shared by every environment (:class:`Layout`);
* ``initial_state(rng)``: one environment's start (positions (n, 2), headings (n,), ball (2,)
  or None), drawn from that environment's generator;
* ``reset(envs)``: the mission state of the environments ``envs`` (B,) bool back to its start;
* ``events(sim, envs)``: the mission schedule (robot loss, pushes, switches) of those envs;
* ``ball_script(times)``: scripted ball velocities (k, B, 2), NaN where the ball rolls freely;
* ``stack(snap)``: the NSB task stack, highest priority first, with per-env desired values;
* ``errors(snap)``: task errors by priority, name -> (B,) (the same names every step);
* ``agent_features(snap)``: per-agent mission features (B, n, k) (:meth:`pack_features`);
* ``reward(m)`` (B,), ``agent_rewards(m)`` (B, n) or None, ``success(m)`` (B,) bool and
  ``terminated(m)`` (B,) bool, from the once-per-step metrics;
* ``target(snap)``: the escorted target (B, 2) or None; ``safety_radius``: the robots' safe
  distance (drawn by the renderer); ``draw_extras(b)``: what the renderer adds for env b;
* ``info(sim)``: mission entries of ``info`` (name -> (B, ...)); default none;
* ``expert(snap, method)``: the expert's velocities when they are not the composition of the
  stack at the measured positions (default None: they are);
* ``n_slots``, ``n_agents``, ``agent_names()``: the robot slots, how many of them (the first)
  are agents, and the agents' names; the other slots are scripted (they run the NSB expert).

The base holds the plumbing a mission would otherwise repeat: the per-snapshot memo, the
obstacle-violation metric of the supervisor's closest level, and the feature packing.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ...controllers.obstacle import KIND_ROBOT

if TYPE_CHECKING:
    from .config import GroundConfig
    from .supervisor import ObstacleLevels

__all__ = ["Scenario", "Layout", "batch_norm", "batch_norm_sum", "offset_bounds", "TASK_UNITS",
           "task_error_unit"]


@dataclass(frozen=True)
class Layout:
    """The static world of a mission, the same in every environment of a batch.

    Attributes:
        arena: walls (xmin, ymin, xmax, ymax) m.
        points: (k, 2) round obstacles m, of radius ``point_radius`` m.
        segments: (k, 2, 2) segment obstacles m, of radius ``segment_radius`` m.
        ball: the ball's radius m, or None (no ball).
        ball_mass: kg (default: the tennis ball's 57 g).
        ball_elasticity, ball_friction: of the ball's shape (Pymunk multiplies the two shapes'
            elasticities and frictions of a contact).
        ball_damping: fraction of the ball's velocity kept after 1 s of rolling.
        robot_elasticity: of the robots' shapes (default 0: robot contacts do not bounce; the
            walls and obstacles are 0, so only the robot-ball contacts see it).
    """

    arena: tuple
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    point_radius: float = 0.0
    segments: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 2)))
    segment_radius: float = 0.005
    ball: float | None = None
    ball_mass: float = 0.057
    ball_elasticity: float = 0.3
    ball_friction: float = 0.3
    ball_damping: float = 0.6
    robot_elasticity: float = 0.0


#: units of the task errors (``info["task_errors"]``) that are not in metres
TASK_UNITS = {"variance": "m^2", "swaps_left": "swaps"}


def task_error_unit(name: str) -> str:
    """The unit of task error ``name`` (m unless :data:`TASK_UNITS` says otherwise)."""
    return TASK_UNITS.get(name, "m")


def merge_reward_weights(self) -> None:
    """``reward_weights`` of the config over the mission's (unknown task names: an error); the
    ``__init__`` step of :class:`Scenario` and of the batched scenario alike."""
    extra = getattr(self.cfg, "reward_weights", None)
    if not extra:
        return
    known = set(type(self).reward_weights) | set(type(self).error_scales)
    bad = sorted(set(extra) - known)
    if bad:
        raise ValueError(f"reward_weights: unknown task(s) {bad}; this mission's are "
                         f"{sorted(known)}")
    self.reward_weights = {**type(self).reward_weights, **{k: float(w) for k, w in extra.items()}}


def per_snapshot(self, snap, compute, *state):
    """``compute(snap)``, evaluated once per snapshot and value of ``state`` (the mission state
    it also reads, e.g. the swap count). The hooks of one step share it: the measured and the
    true snapshot (the same object without noise) are both kept in ``self._memo``. The value is
    shared, so callers must not modify it. (The method of both scenario bases.)"""
    for s, cache in self._memo:
        if s is snap:
            break
    else:
        cache = {}
        self._memo = [(snap, cache)] + self._memo[:1]
    key = (compute.__name__, state)
    if key not in cache:
        cache[key] = compute(snap)
    return cache[key]


def offset_bounds(lo, hi, box):
    """Bounds ``(low (2,), high (2,))`` of ``q - p`` for ``q`` in the box with corners ``lo``,
    ``hi`` (2,) and ``p`` in ``box`` (xmin, ymin, xmax, ymax) (e.g. a target minus a position)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return lo - np.array(box[2:], float), hi - np.array(box[:2], float)


def batch_norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each environment's entries: (B, ...) -> (B,), with the arithmetic of
    :func:`~nsb_gym.envs.core.geometry.norm` (BLAS ``x . x`` of each env's flattened entries,
    through ``vecdot``), so that env b's errors are those of its entries alone."""
    x = np.ascontiguousarray(x.reshape(x.shape[0], -1))
    return np.sqrt(_vecdot(x, x))


def batch_norm_sum(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each environment's entries, (B, ...) -> (B,), summed by ``einsum`` (the
    vessel fleet's arithmetic since its release: its trajectory hashes rest on it)."""
    x = x.reshape(x.shape[0], -1)
    return np.sqrt(np.einsum("bi,bi->b", x, x))


def _vecdot(a, b):
    if hasattr(np, "vecdot"):  # NumPy >= 2.0
        return np.vecdot(a, b)
    return np.matmul(a[:, None, :], b[:, :, None])[:, 0, 0]


class Scenario(ABC):
    """Base class of a batched mission; see the module docstring for the hooks.

    Args:
        cfg: the mission's config.
        n_envs: B, environments in the batch.
    """

    #: mission name, also the module name ``nsb_gym.envs.<name>_v0``
    name = "scenario"
    #: the mission's frozen config dataclass
    config_cls: type[GroundConfig] | None = None
    #: per-variant defaults applied before user kwargs
    variant_defaults: dict = {}
    #: the supervisor's obstacle-avoidance levels (set by each mission's ``__init__``)
    levels: ObstacleLevels
    #: number of per-agent mission features
    n_features = 0
    #: (name, width) of the ``n_features`` agent features, in order (``env.obs_slices``)
    feature_names: tuple = ()
    #: reward weight and scale of each task error (default reward)
    reward_weights: dict = {}
    error_scales: dict = {}

    def __init__(self, cfg, n_envs: int = 1):
        self.cfg = cfg
        self.n_envs = int(n_envs)
        self._memo: list[tuple] = []  # [(snapshot, {key: value})] of the two latest snapshots
        self._merge_reward_weights()

    _merge_reward_weights = merge_reward_weights  # the single scenario's rule

    # plumbing ------------------------------------------------------------------------------
    per_snapshot = per_snapshot  # the single scenario's memo (scenario.per_snapshot)

    def obstacle_violation(self, snap) -> np.ndarray:
        """(B,) largest intrusion ``max(0, d - |p_i - p_o|)`` m into the safe distance of the
        supervisor's closest obstacle level (``self.levels``), 0 while the distance is kept."""
        task = self.levels.closest
        c = task.closest(snap.positions, alive=snap.alive)
        if task.robot_safe_distance == task.safe_distance:
            gap = task.safe_distance - c.dist
        else:
            gap = np.where(c.kind == KIND_ROBOT, task.robot_safe_distance,
                           task.safe_distance) - c.dist
        gap = np.where(snap.alive, gap, -np.inf)
        return np.fmax.reduce(gap, axis=1, initial=0.0)

    def pack_features(self, snap, *blocks) -> np.ndarray:
        """Per-agent features (B, n, k) from blocks shared by the agents of an env, (B,) or
        (B, c), or per agent, (B, n, c) (a per-agent column is (B, n, 1): a 2-D block is always
        shared, so that n = c cannot be mistaken); lost robots' rows are 0."""
        B, n = snap.alive.shape
        cols = []
        for blk in blocks:
            blk = np.asarray(blk, dtype=np.float64)
            if blk.ndim == 1:
                blk = blk[:, None, None]
            elif blk.ndim == 2:
                blk = blk[:, None, :]
            cols.append(np.broadcast_to(blk, (B, n, blk.shape[-1])))
        out = np.concatenate(cols, axis=2) if cols else np.zeros((B, n, 0))
        return np.where(snap.alive[..., None], out, 0.0)

    # slots and agents ----------------------------------------------------------------------
    @property
    def n_slots(self) -> int:
        """Robot slots the sim carries per environment; default ``cfg.n_robots``."""
        return int(self.cfg.n_robots)

    @property
    def n_agents(self) -> int:
        """The first ``n_agents`` slots are the agents (they take the env's actions); the others
        are *scripted*: each step they take the NSB expert's action, their own stack within the
        team stack (e.g. MANET's robot). Default: every slot is an agent."""
        return self.n_slots

    def agent_names(self) -> list:
        """The PettingZoo names of the agent slots; default ``robot_0``, ``robot_1``, ..."""
        return [f"robot_{i}" for i in range(self.n_agents)]

    # hooks ---------------------------------------------------------------------------------
    @abstractmethod
    def layout(self) -> Layout:
        """Mission hook (see the module docstring)."""

    @abstractmethod
    def initial_state(self, rng: np.random.Generator):
        """Mission hook (see the module docstring)."""

    def reset(self, envs: np.ndarray) -> None:
        """Mission state of the environments ``envs`` back to the start; default: none."""

    def events(self, sim, envs: np.ndarray) -> None:
        """Mission schedule of the environments ``envs``; default: none."""

    def ball_script(self, times: np.ndarray):
        """Scripted ball velocities (k, B, 2) m/s at the sub-step times (B, k), NaN where the
        ball rolls freely; default: None (always free)."""
        return None

    @abstractmethod
    def stack(self, snap) -> list:
        """Mission hook (see the module docstring)."""

    @abstractmethod
    def errors(self, snap) -> dict:
        """Mission hook (see the module docstring)."""

    @abstractmethod
    def agent_features(self, snap) -> np.ndarray:
        """Mission hook (see the module docstring)."""

    def reward(self, m) -> np.ndarray:
        """Default shaping (B,): ``-sum_k w_k e_k / s_k - contact_penalty * new_contacts`` with
        the weights ``reward_weights`` (higher priority, larger weight) and scales
        ``error_scales``."""
        r = np.zeros(self.n_envs)
        for name, e in m.errors.items():
            r -= self.reward_weights.get(name, 0.0) * e / self.error_scales.get(name, 1.0)
        return r - self.cfg.contact_penalty * m.new_contacts

    def agent_errors(self, snap):
        """Mission hook: each agent's own share of the per-agent tasks, a dict task -> (B, n) on
        the scale of the team error (e.g. ``sqrt(n) |e_f,i|`` for a formation whose team error
        is the norm over all robots); default None (no per-agent task)."""
        return None

    def agent_rewards(self, m, snap=None):
        """Per-agent rewards (B, n) with ``agent_reward`` (issue 14), else None (every agent gets
        the team reward). Agent i's reward is the team reward with each per-agent task's team
        error replaced by the agent's own (:meth:`agent_errors`): the shared tasks (barycenter,
        obstacle), the contact penalty and any mission bonus stay team terms."""
        if not getattr(self.cfg, "agent_reward", False) or snap is None:
            return None
        own = self.agent_errors(snap)
        team = np.asarray(self.reward(m), dtype=np.float64)
        n = snap.positions.shape[1]
        r = np.repeat(team[:, None], n, axis=1)
        for name, e in (own or {}).items():
            w = self.reward_weights.get(name, 0.0) / self.error_scales.get(name, 1.0)
            r += w * (np.asarray(m.errors[name])[:, None] - e)
        return r

    @abstractmethod
    def success(self, m) -> np.ndarray:
        """Mission hook (see the module docstring)."""

    def terminated(self, m) -> np.ndarray:
        """(B,) bool, episodes that end early; default: never (missions truncate)."""
        return np.zeros(self.n_envs, dtype=bool)

    def target(self, snap):
        """The escorted target (B, 2) m, or None (no target in this mission)."""
        return None

    @property
    def safety_radius(self) -> float:
        """The robots' safe distance m (the renderer draws half of it around each robot)."""
        return float(self.levels.closest.robot_safe_distance)

    def arena(self):
        """Walls (xmin, ymin, xmax, ymax) m; default: the config's ``arena``."""
        return self.cfg.arena

    def feature_bounds(self, box):
        """Bounds ``(low (k,), high (k,))`` of the ``n_features`` mission features of an agent in
        the arena (:func:`~nsb_gym.envs.core.observe.obs_bounds` adds 0, a lost robot's value,
        and the float32 margin), given ``box`` (xmin, ymin, xmax, ymax) m that every measured
        robot position stays in, or None (positions unbounded). Default: -inf, inf (a mission
        that cannot bound its features)."""
        k = self.n_features
        return np.full(k, -np.inf), np.full(k, np.inf)

    def returns(self) -> dict:
        """How many times each agent slot can come back after a loss in one episode, {slot:
        count}: the single PettingZoo env's ``remove_failed`` names each return as a new agent
        (``robot_i_r1``, ...); default none."""
        return {}

    def info(self, sim) -> dict:
        """Mission state the envs add to ``info`` (name -> (B, ...) array); default none."""
        return {}

    def expert(self, snap, method: str):
        """The expert's planar velocities (B, n, 2) m/s at the measured snapshot, for a mission
        whose guidance is not the composition of its stack at the measured positions (e.g. the
        vessel fleet's reference fleet); default None: ``method``'s composition of
        :meth:`stack` (the sim computes it)."""
        return None

    #: progress's stall tolerance override (error-scale units); None: the config's
    stall_tolerance: float | None = None

    def progress(self, snap) -> np.ndarray:
        """How far each env is from its goal, (B,): the sum of its task errors below the
        obstacle level (every entry of :meth:`errors` but ``"obstacle"``), each in units of its
        ``error_scales`` entry (1 if none). The stall supervisor watches it
        (:class:`~nsb_gym.envs.core.supervisor.StallSupervisor`)."""
        scales = getattr(self, "error_scales", {})
        out = None
        for k, e in self.errors(snap).items():
            if k == "obstacle":
                continue
            term = np.abs(np.asarray(e, dtype=np.float64)) / float(scales.get(k, 1.0))
            out = term if out is None else out + term
        return np.zeros(snap.positions.shape[0]) if out is None else out

    def supervise(self, snap, envs, reset: bool = False) -> None:
        """Once per control step (and at a reset, ``reset=True``) of the envs ``envs`` (B,)
        bool, after the events: the stall supervisor's update from the measured snapshot, if
        the mission's obstacle levels have one (``stall_escape``)."""
        stall = getattr(getattr(self, "levels", None), "stall", None)
        if stall is None:
            return
        if reset:
            stall.reset(envs, snap.time)
        else:
            stall.update(self.progress(snap), snap.time, envs)

    def draw_state(self, sim, b: int) -> dict:
        """Time-varying geometry the renderer adds for environment ``b`` of ``sim`` (the keys of
        :meth:`draw_extras` and 'path' (k, 2), 'arrow' (origin, vector), 'text', 'hull'
        (length, beam) m, 'circles' [(centre, radius)], 'links' [(a, b)], 'chain' (k, 2),
        'marked' (k, 2) robots drawn apart, 'star' (2,) a base, 'targets' (k, 2),
        'barycenter' False to hide it); default none."""
        return {}

    def draw_extras(self, b: int) -> dict:
        """Geometry the renderer adds for environment ``b``: {'target': (2,), 'slots': (n, 2),
        'circle': (centre (2,), radius)}."""
        return {}
