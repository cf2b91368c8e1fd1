r"""Priority composition of task velocities: NSB (3.7-3.8) and the two baselines of 3.1.

A *stack* is a list of ``(task, sigma_d)`` or ``(task, sigma_d, sigma_d_dot)``, highest priority
first. Three compositions share it, so the thesis' comparison is one argument away
(:func:`combine` with ``method="nsb" | "layered" | "motor_schema"``):

* :func:`compose`, NSB (3.7)-(3.8): :math:`v = v_1 + N_1 (v_2 + N_2 (v_3 + \dots))`, evaluated
  bottom-up as :math:`v^{(i)} = v_i + N_i v^{(i+1)}`. Cost: one velocity and one projection per level,
  each O(n).
* :func:`layered`, competitive (3.1.1): for every vehicle, only the highest-priority task that is
  active for it acts (obstacle rows are per vehicle; aggregate tasks act while their error norm
  exceeds ``tolerance``).
* :func:`motor_schema`, cooperative (3.1.2): the weighted sum of the task velocities, saturated.

:func:`saturate` is the per-robot (or uniform) velocity-norm saturation used by all three.

Batches. Every function here also takes a batch of B configurations, ``p`` (B, n, 2) (``v``
(B, n, 2) for :func:`saturate`) with ``alive`` (B, n) bool (None: every robot), and returns
(B, n, 2): env ``b``'s output is the single-configuration one of ``p[b][alive[b]]`` (to
rounding), the composition (3.7)-(3.8) evaluated for all envs at once, bottom-up as above (no loop
over the envs). Lost robots keep their slot and get zero velocity; the tasks leave them out of
every aggregate (see "Batches" in :class:`~nsb_gym.controllers.tasks.Task`). ``sigma_d`` of a
level is shared, (m,), or per env, (B, m). In :func:`layered` an aggregate task is active in env
b while its error norm in env b exceeds ``tolerance``; :func:`saturate` clips each robot
(``per_robot``) or scales each env by its own factor (``uniform``) and leaves the dead robots'
entries as they are.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validate import _all_finite, as_alive, as_batch_positions, as_positions, single_only
from .errors import InvalidInput
from .tasks import Task, _bf, _bz, _zdot

__all__ = ["compose", "compose_terms", "layered", "motor_schema", "combine", "saturate",
           "LevelTerm", "ComposeTerms", "METHODS"]

METHODS = ("nsb", "layered", "motor_schema")


def saturate(v: ArrayLike, max_speed: ArrayLike | None, mode: str = "per_robot", *,
             alive: ArrayLike | None = None) -> np.ndarray:
    """Saturate planar velocities ``v`` (n, 2) to norm ``max_speed`` (m/s).

    ``mode="per_robot"`` clips each robot's norm independently (what a vehicle's actuators do);
    ``mode="uniform"`` scales all robots by one factor so the fastest is at ``max_speed``, which keeps
    the direction of the stacked vector and hence every null-space property of an NSB output.
    ``max_speed`` is a scalar or an (n,) array (per_robot only); ``None`` or inf returns a copy.

    A batch ``v`` (B, n, 2) with ``alive`` (B, n) saturates every env as the single call on
    ``v[b][alive[b]]`` would (``uniform``: one factor per env, set by its fastest alive robot;
    ``max_speed`` may also be (B, n) for ``per_robot``); dead robots' entries are returned as given.
    """
    if np.ndim(v) == 3:
        return _saturate_b(v, max_speed, mode, alive)
    single_only(alive)
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 2:
        raise InvalidInput(f"v: expected an (n, 2) array of velocities, got shape {v.shape}")
    if mode not in ("per_robot", "uniform"):
        raise InvalidInput(f"mode: unknown saturation mode {mode!r}; expected 'per_robot' or 'uniform'")
    if max_speed is None:
        return v.copy()
    vmax = np.asarray(max_speed, dtype=np.float64)
    if np.any(np.isnan(vmax)) or np.any(vmax < 0):
        raise InvalidInput(f"max_speed: must be >= 0, got {max_speed}")
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))
    if mode == "per_robot":
        scale = np.minimum(1.0, np.divide(vmax, norm, out=np.ones_like(norm), where=norm > vmax))
        return v * scale[:, None]
    if mode == "uniform":
        if vmax.ndim != 0:
            raise InvalidInput("max_speed: uniform saturation takes a scalar max_speed")
        peak = norm.max(initial=0.0)
        return v * (float(vmax) / peak) if peak > vmax else v.copy()
    raise InvalidInput(f"mode: unknown saturation mode {mode!r}; expected 'per_robot' or 'uniform'")


def _saturate_b(v, max_speed, mode, alive):
    """Batched :func:`saturate`, v (B, n, 2)."""
    v = np.asarray(v, dtype=np.float64)
    if v.shape[2] != 2 or v.shape[0] < 1 or v.shape[1] < 1:
        raise InvalidInput(f"v: expected a (B, n, 2) batch of velocities, got shape {v.shape}")
    if mode not in ("per_robot", "uniform"):
        raise InvalidInput(f"mode: unknown saturation mode {mode!r}; expected 'per_robot' or "
                           f"'uniform'")
    alive = as_alive(alive, v.shape[:2])
    if max_speed is None:
        return v.copy()
    vmax = np.asarray(max_speed, dtype=np.float64)
    if np.any(np.isnan(vmax)) or np.any(vmax < 0):
        raise InvalidInput(f"max_speed: must be >= 0, got {max_speed}")
    full = bool(alive.all())
    z = _bz(v)  # (B, n) complex x + iy: no broadcast over a trailing axis of two
    norm = np.sqrt(_zdot(z, z))  # the single path's einsum("ij,ij->i", v, v), bit for bit
    if mode == "per_robot":
        if vmax.shape not in ((), v.shape[1:2], v.shape[:2]):
            raise InvalidInput(f"max_speed: expected a scalar, ({v.shape[1]},) or {v.shape[:2]} "
                               f"for per_robot saturation, got shape {vmax.shape}")
        vm = np.broadcast_to(vmax, norm.shape)
        scale = np.minimum(1.0, np.divide(vm, norm, out=np.ones_like(norm), where=norm > vm))
        if not full:
            scale[~alive] = 1.0
        return _bf(z * scale)
    if vmax.ndim != 0:
        raise InvalidInput("max_speed: uniform saturation takes a scalar max_speed")
    peak = (norm if full else np.where(alive, norm, 0.0)).max(axis=1, initial=0.0)
    factor = np.divide(float(vmax), peak, out=np.ones_like(peak), where=peak > vmax)
    out = z * factor[:, None]
    return _bf(out if full else np.where(alive, out, z))


def _finite(v, p):
    """``v``, or :class:`InvalidInput` if it is not finite: with finite inputs that is an
    overflow (positions or desired values too large for float64 arithmetic)."""
    if not _all_finite(np.asarray(v)):
        scale = float(np.abs(np.asarray(p, dtype=np.float64)).max(initial=0.0))
        raise InvalidInput(f"p: the composition overflowed (largest |coordinate| {scale:.3g} m); "
                           f"positions and desired values must be small enough for float64 "
                           f"products (rescale the problem)")
    return v


def _levels(stack):
    out = []
    if not isinstance(stack, (list, tuple)) or len(stack) == 0:
        raise InvalidInput("stack: expected a non-empty list of (task, sigma_d[, sigma_d_dot])")
    for k, entry in enumerate(stack):
        if not isinstance(entry, (list, tuple)) or len(entry) not in (2, 3):
            raise InvalidInput(f"stack[{k}]: expected (task, sigma_d) or (task, sigma_d, sigma_d_dot)")
        task = entry[0]
        if not isinstance(task, Task):
            raise InvalidInput(f"stack[{k}]: {task!r} is not an nsb_gym.controllers Task")
        out.append((task, entry[1], entry[2] if len(entry) == 3 else None))
    return out


def _level_state(task, p, shared, sigma_d, v_lower, states):
    """A level's prepared state and ``sigma_d`` for a composition: ``_prepare_shared``, recorded in
    ``states`` (if given) before gating, then restricted by ``_gate`` for gated tasks."""
    st = task._prepare_shared(p, shared)
    if states is not None:
        states[id(task)] = st
    if task.gated:
        st, sigma_d = task._gate(st, sigma_d, v_lower)
    return st, sigma_d


def _batch_inputs(p, alive) -> tuple[np.ndarray, np.ndarray]:
    p = as_batch_positions(p)
    return p, as_alive(alive, p.shape[:2])


def _level_state_b(task, p, alive, shared, sigma_d, v_lower, states):
    """Batched :func:`_level_state`: ``_prepare_b``, recorded, then ``_gate_b`` if gated."""
    st = task._prepare_b(p, alive, shared)
    if states is not None:
        states[id(task)] = st
    if task.gated:
        st, sigma_d = task._gate_b(st, sigma_d, v_lower)
    return st, sigma_d


def _compose_b(p, alive, levels, states):
    v = None
    shared = {}
    for task, sd, sdd in reversed(levels):
        state, sd = _level_state_b(task, p, alive, shared, sd, v, states)
        vi = task._velocity_b(state, sd, sdd)[0]
        v = vi if v is None else vi + task._null_b(state, v)
    return v


def _compose_terms_b(p, alive, levels):
    shared = {}
    own, v = [], None
    for task, sd, sdd in reversed(levels):
        st, sd = _level_state_b(task, p, alive, shared, sd, v, None)
        vi, sig, e = task._velocity_b(st, sd, sdd)
        own.append((st, vi, sig, e))
        v = vi if v is None else vi + task._null_b(st, v)
    own.reverse()
    terms = []
    for k, ((task, _, _), (_, vi, sig, e)) in enumerate(zip(levels, own, strict=True)):
        c = vi
        for j in range(k - 1, -1, -1):
            c = levels[j][0]._null_b(own[j][0], c)
        terms.append(LevelTerm(task, sig, e, vi, c))
    total = np.sum([t.contribution for t in terms], axis=0)
    return ComposeTerms(total, tuple(terms))


def _layered_b(p, alive, levels, tolerance, states):
    v = np.zeros(p.shape)
    free = alive.copy()
    shared = {}
    for task, sd, sdd in levels:
        st, sd = _level_state_b(task, p, alive, shared, sd, None, states)
        vi, _, e = task._velocity_b(st, sd, sdd)
        take = free & task._active_vehicles_b(st, e, tolerance)
        v[take] = vi[take]
        free &= ~take
        if not free.any():
            break
    return v


@dataclass(frozen=True)
class LevelTerm:
    """One priority level of an NSB composition.

    Attributes:
        task: the task object.
        sigma: task value (m,).
        error: sigma_d - sigma (m,).
        velocity: the task's own velocity v_i (3.6), (n, 2).
        contribution: what the level adds to the output, N_1 ... N_{i-1} v_i, (n, 2).

    For a batch every array has a leading B axis: (B, m) and (B, n, 2).
    """

    task: Task
    sigma: np.ndarray
    error: np.ndarray
    velocity: np.ndarray
    contribution: np.ndarray


@dataclass(frozen=True)
class ComposeTerms:
    """Inspectable NSB composition: ``velocity`` (n, 2) and one :class:`LevelTerm` per level."""

    velocity: np.ndarray
    levels: tuple

    @property
    def errors(self) -> tuple:
        """Task errors by priority, each (m_i,)."""
        return tuple(t.error for t in self.levels)


def compose(p: ArrayLike, stack: Sequence[Sequence[Any]], *, alive: ArrayLike | None = None,
            _states: dict | None = None) -> np.ndarray:
    """NSB composition (3.7)-(3.8) of ``stack`` at positions ``p``; returns (n, 2) velocities (m/s).

    A batch ``p`` (B, n, 2) with ``alive`` (B, n) returns (B, n, 2) (see "Batches" above).
    ``_states`` (internal, also on :func:`layered` and :func:`motor_schema`): a dict that receives
    every task's prepared state at ``p`` (before any gating), keyed by ``id(task)``, so that a
    caller at the same ``p`` (the residual projector) need not prepare the tasks again (for a
    batch, the batched states).
    """
    if np.ndim(p) == 3:
        return _finite(_compose_b(*_batch_inputs(p, alive), _levels(stack), _states), p)
    single_only(alive)
    p = as_positions(p)
    levels = _levels(stack)
    v = None
    shared: dict[type, Any] = {}
    for task, sd, sdd in reversed(levels):
        state, sd = _level_state(task, p, shared, sd, v, _states)
        vi = task._velocity(state, sd, sdd)[0]
        v = vi if v is None else vi + task._null(state, v)
    return _finite(v, p)


def compose_terms(p: ArrayLike, stack: Sequence[Sequence[Any]], *,
                  alive: ArrayLike | None = None) -> ComposeTerms:
    """NSB composition with every level's sigma, error, own velocity and contribution.

    The contributions sum to :func:`compose`'s output. Costs O(L^2) projections for L levels, so
    use :func:`compose` in hot loops and this for ``info`` and debugging. A batch ``p`` (B, n, 2)
    with ``alive`` gives batched terms (a leading B axis on every array).
    """
    if np.ndim(p) == 3:
        terms = _compose_terms_b(*_batch_inputs(p, alive), _levels(stack))
        _finite(terms.velocity, p)
        return terms
    single_only(alive)
    p = as_positions(p)
    levels = _levels(stack)
    shared: dict[type, Any] = {}
    # bottom-up, as compose: gated tasks see the velocity composed below them
    own, v = [], None
    for task, sd, sdd in reversed(levels):
        st, sd = _level_state(task, p, shared, sd, v, None)
        vi, sig, e = task._velocity(st, sd, sdd)
        own.append((st, vi, sig, e))
        v = vi if v is None else vi + task._null(st, v)
    own.reverse()
    terms = []
    for k, ((task, _, _), (st, vi, sig, e)) in enumerate(zip(levels, own)):
        c = vi
        for j in range(k - 1, -1, -1):
            c = levels[j][0]._null(own[j][0], c)
        terms.append(LevelTerm(task, sig, e, vi, c))
    total = np.sum([t.contribution for t in terms], axis=0)
    return ComposeTerms(_finite(total, p), tuple(terms))


def layered(p: ArrayLike, stack: Sequence[Sequence[Any]], tolerance: float = 1e-3, *,
            alive: ArrayLike | None = None, _states: dict | None = None) -> np.ndarray:
    """Competitive / layered coordination (3.1.1): per vehicle, only the highest active task acts.

    A per-vehicle task (obstacle avoidance, circle, goal) is active for the vehicles whose own row
    error exceeds ``tolerance``; an aggregate task (barycenter, variance, formation, perimeter) is
    active for every vehicle while its error norm exceeds ``tolerance``. Vehicles with no active
    task get zero velocity. A batch ``p`` (B, n, 2) with ``alive`` decides per env and vehicle.
    """
    if np.ndim(p) == 3:
        return _finite(_layered_b(*_batch_inputs(p, alive), _levels(stack), tolerance, _states), p)
    single_only(alive)
    p = as_positions(p)
    n = p.shape[0]
    v = np.zeros((n, 2))
    free = np.ones(n, dtype=bool)
    shared: dict[type, Any] = {}
    for task, sd, sdd in _levels(stack):
        st, sd = _level_state(task, p, shared, sd, None, _states)
        vi, _, e = task._velocity(st, sd, sdd)
        take = free & task._active_vehicles(st, e, tolerance)
        v[take] = vi[take]
        free &= ~take
        if not free.any():
            break
    return _finite(v, p)


def motor_schema(p: ArrayLike, stack: Sequence[Sequence[Any]], weights: ArrayLike | None = None,
                 max_speed: ArrayLike | None = None, *, alive: ArrayLike | None = None,
                 _states: dict | None = None) -> np.ndarray:
    """Cooperative / motor-schema coordination (3.1.2): ``saturate(sum_i w_i v_i, max_speed)``.

    ``weights`` defaults to 1 per level; ``max_speed`` (m/s) None means no saturation. A batch
    ``p`` (B, n, 2) with ``alive`` returns (B, n, 2) (per-robot saturation of the alive robots).
    """
    batch = np.ndim(p) == 3
    if batch:
        p, alive = _batch_inputs(p, alive)
    else:
        single_only(alive)
        p = as_positions(p)
    levels = _levels(stack)
    w = np.ones(len(levels)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(levels),) or not np.isfinite(w).all():
        raise InvalidInput(f"weights: expected {len(levels)} finite weights, got {w.shape}")
    if batch:
        v = np.zeros(p.shape)
        shared: dict[type, Any] = {}
        for wi, (task, sd, sdd) in zip(w, levels, strict=True):
            st, sd = _level_state_b(task, p, alive, shared, sd, None, _states)
            v += wi * task._velocity_b(st, sd, sdd)[0]
        return _finite(saturate(v, max_speed, alive=alive), p)
    v = np.zeros_like(p)
    shared = {}
    for wi, (task, sd, sdd) in zip(w, levels):
        st, sd = _level_state(task, p, shared, sd, None, _states)
        v += wi * task._velocity(st, sd, sdd)[0]
    return _finite(saturate(v, max_speed), p)


def combine(p: ArrayLike, stack: Sequence[Sequence[Any]], method: str = "nsb", *,
            alive: ArrayLike | None = None, **kwargs: Any) -> np.ndarray:
    """Compose ``stack`` with ``method`` in ``METHODS`` ("nsb", "layered", "motor_schema").

    ``alive`` (B, n) goes with a batch ``p`` (B, n, 2) (see "Batches" above).
    """
    if method == "nsb":
        return compose(p, stack, alive=alive, **kwargs)
    if method == "layered":
        return layered(p, stack, alive=alive, **kwargs)
    if method == "motor_schema":
        return motor_schema(p, stack, alive=alive, **kwargs)
    raise InvalidInput(f"method: unknown composition {method!r}; expected one of {METHODS}")
