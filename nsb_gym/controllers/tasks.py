r"""Task functions of the Null-Space-based Behavioral (NSB) control (thesis ch. 3-4).

Glossary (thesis symbols, kept inside ``controllers/``):

* ``p``: positions, float64 (n, 2) in m; the stacked vector of the thesis is ``p.ravel()``
  (columns x1, y1, x2, y2, ...).
* ``sigma = f(p)``: the task variable, shape (m,); ``J = df/dp``: its (m, 2n) Jacobian.
* ``Lambda``: the task gain, a positive scalar or an (m, m) positive-definite matrix.
* Task velocity (3.6): :math:`v = J^\dagger (\dot\sigma_d + \Lambda (\sigma_d - \sigma))`.
* Null-space projection: :math:`N v = (I - J^\dagger J) v`.

Every task exposes ``value``, ``jacobian`` (dense, for analysis and tests only), ``error``,
``velocity`` and ``null_project``. ``velocity`` and ``null_project`` are O(n) closed forms; nothing
of size (2n)^2 is built outside ``jacobian()``.

Singularity robustness (4.1.3, ref. [45]). Where a Jacobian row can vanish (zero variance, a robot on
the circle centre, coincident robots, a robot on its obstacle) the pseudo-inverse is the damped
least-squares one, :math:`J^T (J J^T + \lambda^2 I)^{-1}`, with the *variable* damping of
Nakamura/Chiaverini applied to each singular value ``s`` of the row block:
:math:`\lambda^2 = \lambda_{max}^2 (1 - (s/\epsilon)^2)` for ``s < eps`` and 0 otherwise
(defaults ``damping_eps = 1e-2``, ``damping_max = 1e-2``). Away from singularities (``s >= eps``)
the pseudo-inverse is therefore exact; at a singularity the output stays finite (a zero row gives a
zero velocity and an identity projector).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import sparse

from ._validate import (
    as_alive,
    as_batch_positions,
    as_batch_velocities,
    as_batch_vector,
    as_positions,
    as_vector,
    as_velocities,
    check_gain,
    single_only,
)
from .errors import InvalidInput, TaskDefinitionError

__all__ = [
    "Task",
    "Barycenter",
    "Variance",
    "AxisVariance",
    "RigidFormation",
    "Circle",
    "Perimeter",
    "Sides",
    "MoveToGoal",
]

DAMPING_EPS = 1e-2
DAMPING_MAX = 1e-2


class Task:
    """Base class of an NSB task function.

    Subclasses implement ``_prepare(p) -> state`` (geometry shared by the other hooks),
    ``_dim(state)``, ``_value(state)``, ``_pinv(state, x)`` (:math:`J^\\dagger x`, returning (n, 2)),
    ``_null(state, v)`` (:math:`(I - J^\\dagger J) v`) and ``_jacobian(state)``; optionally
    ``_prepare_shared(p, shared)``, the ``_prepare`` the compositions call, which may reuse geometry
    other levels of the same stack already computed (``shared``, one dict per evaluation).

    Batches. ``value``, ``error``, ``velocity`` and ``null_project`` also take a batch of B
    configurations, ``p`` (B, n, 2) with ``alive`` (B, n) bool (None: every robot), and return
    the same quantities with a leading B axis: env ``b``'s result is the single-configuration one
    of ``p[b][alive[b]]`` (to rounding). Robots lost from an env keep their slot: they are left out
    of every aggregate (barycenter, variance, formation offsets, perimeter polygon), get zero task
    velocity (3.6), and their entries of ``v`` pass through the projection unchanged. Rows are fixed
    slots (m does not depend on the geometry: 2 for the barycenter, 1 for the variance, 2n for the
    formation, n for the circle, ...); a slot that does not exist in an env (a dead robot's row, or
    every row of an env without robots) has value and error 0 and contributes nothing. ``sigma_d``
    is shared, (m,), or per env, (B, m); Circle's centre and Perimeter's target may be one point
    per env, (B, 2). Subclasses implement the batched hooks ``_prepare_b``, ``_value_b``,
    ``_pinv_b``, ``_null_b``, ``_rows_b`` and ``_m_b`` (see "batches" below), with the damping of
    the single path applied per env and row.

    Args:
        gain: Lambda, a positive scalar or an (m, m) symmetric positive-definite matrix.
        damping_eps: singular value below which damping starts (see module docstring).
        damping_max: maximum damping factor lambda_max.
    """

    #: whether a scalar ``sigma_d`` is broadcast to the task dimension
    scalar_sigma_ok = False
    #: True for tasks whose rows each belong to one vehicle (layered baseline selects per vehicle)
    per_vehicle = False
    #: True for tasks whose rows depend on the velocity of the lower-priority levels (see ``_gate``)
    gated = False

    if TYPE_CHECKING:  # the hooks subclasses implement (see above), declared for type checkers only
        def _prepare(self, p: np.ndarray) -> Any: ...
        def _n(self, state: Any) -> int: ...
        def _value(self, state: Any) -> np.ndarray: ...
        def _pinv(self, state: Any, x: np.ndarray) -> np.ndarray: ...
        def _null(self, state: Any, v: np.ndarray) -> np.ndarray: ...
        def _jacobian(self, state: Any) -> np.ndarray: ...
        def _value_b(self, s: Any) -> np.ndarray: ...
        def _pinv_b(self, s: Any, x: np.ndarray) -> np.ndarray: ...
        def _null_b(self, s: Any, v: np.ndarray) -> np.ndarray: ...

    def __init__(self, gain: ArrayLike = 1.0, *, damping_eps: float = DAMPING_EPS,
                 damping_max: float = DAMPING_MAX):
        self.gain = gain
        if not (np.isfinite(damping_eps) and damping_eps > 0):
            raise TaskDefinitionError(f"damping_eps: must be finite and > 0, got {damping_eps}")
        if not (np.isfinite(damping_max) and damping_max > 0):
            raise TaskDefinitionError(f"damping_max: must be finite and > 0, got {damping_max}")
        self.damping_eps = float(damping_eps)
        self.damping_max = float(damping_max)

    # ----------------------------------------------------------------------------- gain
    @property
    def gain(self) -> float | np.ndarray:
        """Lambda: a float, or a copy-on-set (m, m) positive-definite matrix."""
        return self._gain

    @gain.setter
    def gain(self, value: ArrayLike) -> None:
        self._gain = check_gain(value)

    def _apply_gain(self, e: np.ndarray) -> np.ndarray:
        g = self._gain
        if isinstance(g, float):
            return e if g == 1.0 else g * e  # 1.0 * e is e, bit for bit
        if g.shape[0] != e.shape[0]:
            raise InvalidInput(
                f"gain: matrix gain is {g.shape} but {type(self).__name__} has dimension "
                f"m = {e.shape[0]} here; use a scalar gain or an ({e.shape[0]}, {e.shape[0]}) matrix"
            )
        return g @ e

    def _gate(self, state, sigma_d, v_lower):
        """For ``gated`` tasks: the state (and ``sigma_d``) restricted to the rows that act given
        ``v_lower`` (n, 2), the velocity the lower-priority levels compose, or None when no
        composition below is known (layered, motor schema)."""
        return state, sigma_d

    def _prepare_shared(self, p, shared: dict):
        """``_prepare(p)`` for a composition: ``shared`` is a dict that lives for one evaluation of
        a stack at ``p``, where tasks may keep geometry other tasks reuse (e.g. the deviations
        from the barycenter)."""
        return self._prepare(p)

    def _inv_sq_scalar(self, s2: float) -> float:
        """:meth:`_inv_sq` of one Python float (the same arithmetic, without array overhead)."""
        eps2 = self.damping_eps**2
        if s2 < eps2:
            return 1.0 / (s2 + self.damping_max**2 * (1.0 - s2 / eps2))
        return 1.0 / (s2 + 0.0)

    def _inv_sq(self, s2: np.ndarray) -> np.ndarray:
        """1 / (s^2 + lambda^2(s)) with the variable damping of the module docstring."""
        eps2 = self.damping_eps**2
        s2 = np.asarray(s2)
        if s2.size == 0 or s2.min() >= eps2:  # no damping (the common case): the same 1 / s^2
            return 1.0 / s2
        lam2 = np.where(s2 < eps2, self.damping_max**2 * (1.0 - s2 / eps2), 0.0)
        return 1.0 / (s2 + lam2)

    # ----------------------------------------------------------------------------- public API
    # Every public method takes one configuration ``p`` (n, 2) or a batch ``p`` (B, n, 2) with
    # ``alive`` (B, n) (see "Batches" in the class docstring); batched results have a leading B.
    def value(self, p: ArrayLike, alive: ArrayLike | None = None) -> np.ndarray:
        """Task variable sigma = f(p), shape (m,), or (B, m) for a batch."""
        if np.ndim(p) == 3:
            return self._value_b(self._prepare_batch(p, alive))
        single_only(alive)
        return self._value(self._prepare(as_positions(p)))

    def jacobian(self, p: ArrayLike) -> np.ndarray:
        """Dense (m, 2n) Jacobian, columns x1, y1, x2, y2, ... (analysis and tests only)."""
        return self._jacobian(self._prepare(as_positions(p)))

    def sparse_jacobian(self, p: ArrayLike, exact: bool = True) -> sparse.csr_array:
        """The (m, 2n) Jacobian as a SciPy CSR array, O(nnz) (used to project learned residuals).

        ``exact=True`` gives the full derivative of :meth:`value`; ``exact=False`` the matrix NSB
        inverts (:meth:`jacobian`). They differ only for :class:`ObstacleAvoidance` (cross terms
        of robot-robot rows).
        """
        s = self._prepare(as_positions(p))
        r, c, v, m = self._coo(s, bool(exact))
        return sparse.csr_array((v, (r, c)), shape=(m, 2 * self._n(s)))

    def jacobian_entries(self, p: ArrayLike, exact: bool = True
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Nonzero entries of :meth:`sparse_jacobian` as plain arrays ``(rows, cols, values, m)``
        (no SciPy object: the cheap form the residual projection uses every step)."""
        return self._coo(self._prepare(as_positions(p)), bool(exact))

    def null_basis(self, p: ArrayLike) -> np.ndarray | None:
        """Orthonormal basis (2n, q) of the null space of J for tasks whose rows span almost all
        of R^2n (so projecting onto their null space is cheaper through the basis), else None."""
        return None

    def error(self, p: ArrayLike, sigma_d: ArrayLike, alive: ArrayLike | None = None) -> np.ndarray:
        """Task error sigma_d - sigma, shape (m,), or (B, m) for a batch (0 in rows that do
        not exist: dead robots, inactive obstacle rows)."""
        if np.ndim(p) == 3:
            s = self._prepare_batch(p, alive)
            return self._error_b(s, self._sigma_d_b(sigma_d, s), self._value_b(s))
        single_only(alive)
        s = self._prepare(as_positions(p))
        sig = self._value(s)
        return self._sigma_d(sigma_d, sig.shape[0], s) - sig

    def velocity(self, p: ArrayLike, sigma_d: ArrayLike, sigma_d_dot: ArrayLike | None = None,
                 alive: ArrayLike | None = None) -> np.ndarray:
        """Task velocity (3.6): J^+ (sigma_d_dot + Lambda (sigma_d - sigma)), shape (n, 2) in m/s,
        or (B, n, 2) for a batch (dead robots 0)."""
        if np.ndim(p) == 3:
            return self._velocity_b(self._prepare_batch(p, alive), sigma_d, sigma_d_dot)[0]
        single_only(alive)
        return self._velocity(self._prepare(as_positions(p)), sigma_d, sigma_d_dot)[0]

    def null_project(self, p: ArrayLike, v: ArrayLike, alive: ArrayLike | None = None) -> np.ndarray:
        """Project velocities into the task's null space: (I - J^+ J) v, shape (n, 2), or
        (B, n, 2) for a batch (dead robots' entries pass through)."""
        if np.ndim(p) == 3:
            s = self._prepare_batch(p, alive)
            return self._null_b(s, as_batch_velocities(v, s.B, s.n))
        single_only(alive)
        p = as_positions(p)
        return self._null(self._prepare(p), as_velocities(v, p.shape[0]))

    # ----------------------------------------------------------------------------- internals
    def _sigma_d(self, sigma_d, m: int, state) -> np.ndarray:
        return as_vector(sigma_d, m, "sigma_d", allow_scalar=self.scalar_sigma_ok)

    def _velocity(self, state, sigma_d, sigma_d_dot):
        """Return (velocity (n, 2), sigma (m,), error (m,)) for a prepared state."""
        sig = self._value(state)
        m = sig.shape[0]
        e = self._sigma_d(sigma_d, m, state) - sig
        x = self._apply_gain(e)
        if sigma_d_dot is not None:
            x = x + as_vector(sigma_d_dot, m, "sigma_d_dot", allow_scalar=self.scalar_sigma_ok)
        return self._pinv(state, x), sig, e

    def _coo(self, state, exact: bool):
        # tasks with a few dense rows (barycenter, variance, perimeter): O(m n) entries
        J = self._jacobian(state)
        r, c = np.nonzero(J)
        return r, c, J[r, c], J.shape[0]

    def _active_vehicles(self, state, e: np.ndarray, tolerance: float) -> np.ndarray:
        """Vehicles this task acts on in the layered baseline: all while |e| > tolerance."""
        n = self._n(state)
        return np.full(n, bool(e.size) and float(np.linalg.norm(e)) > tolerance)

    # ----------------------------------------------------------------------------- batches
    # The batched hooks mirror the single ones on a batch state (any object with ``B``, ``n``
    # and ``alive`` (B, n)): ``_prepare_b(p, alive, shared)``, ``_value_b(s) -> (B, m)``,
    # ``_pinv_b(s, x (B, m)) -> (B, n, 2)``, ``_null_b(s, v (B, n, 2)) -> (B, n, 2)``,
    # ``_rows_b(s) -> (B, m) bool or None`` (the rows that exist; None: all), optionally
    # ``_gate_b`` and ``_active_vehicles_b``. Rows are fixed slots (m does not depend on the
    # geometry), so one shape serves the whole batch; a missing row has zero error and an
    # identity projector. Dead robots get zero velocity and their entries pass through ``_null_b``.
    def _prepare_batch(self, p, alive):
        """Validate a batch and prepare it (public entry points)."""
        p = as_batch_positions(p)
        return self._prepare_b(p, as_alive(alive, p.shape[:2]), {})

    def _prepare_b(self, p, alive, shared: dict):
        raise TaskDefinitionError(f"{type(self).__name__} does not support batches")

    def _rows_b(self, s):
        return None

    def _inv_sq_b(self, s2: np.ndarray) -> np.ndarray:
        """:meth:`_inv_sq` element-wise on a batch (the same floats, per env and row)."""
        eps2 = self.damping_eps**2
        if s2.size == 0 or s2.min() >= eps2:
            return 1.0 / s2
        lam2 = np.where(s2 < eps2, self.damping_max**2 * (1.0 - s2 / eps2), 0.0)
        return 1.0 / (s2 + lam2)

    def _sigma_d_b(self, sigma_d, s) -> np.ndarray:
        m = self._m_b(s)
        return as_batch_vector(sigma_d, s.B, m, "sigma_d", allow_scalar=self.scalar_sigma_ok)

    def _m_b(self, s) -> int:
        """Row slots of the batch state."""
        return self._value_b(s).shape[1]

    def _error_b(self, s, sigma_d, sig):
        e = sigma_d - sig
        rows = self._rows_b(s)
        return e if rows is None else np.where(rows, e, 0.0)

    def _apply_gain_b(self, e: np.ndarray) -> np.ndarray:
        g = self._gain
        if isinstance(g, float):
            return e if g == 1.0 else g * e
        if g.shape[0] != e.shape[1]:
            raise InvalidInput(
                f"gain: matrix gain is {g.shape} but {type(self).__name__} has {e.shape[1]} row "
                f"slots in this batch; use a scalar gain or an ({e.shape[1]}, {e.shape[1]}) matrix")
        return e @ g.T

    def _velocity_b(self, s, sigma_d, sigma_d_dot):
        """(velocity (B, n, 2), sigma (B, m), error (B, m)) of a batch state."""
        sig = self._value_b(s)
        e = self._error_b(s, self._sigma_d_b(sigma_d, s), sig)
        x = self._apply_gain_b(e)
        if sigma_d_dot is not None:
            x = x + as_batch_vector(sigma_d_dot, s.B, sig.shape[1], "sigma_d_dot",
                                    allow_scalar=self.scalar_sigma_ok)
        if sigma_d_dot is not None or not isinstance(self._gain, float):
            # a matrix gain (or sigma_d_dot) may fill rows that do not exist: switch them off
            rows = self._rows_b(s)
            if rows is not None:
                x = np.where(rows, x, 0.0)
        return self._pinv_b(s, x), sig, e

    def _gate_b(self, s, sigma_d, v_lower):
        """Batched :meth:`_gate`: the state with rows switched off (``_rows_b``)."""
        return s, sigma_d

    def _active_vehicles_b(self, s, e: np.ndarray, tolerance: float) -> np.ndarray:
        """Batched :meth:`_active_vehicles`, (B, n) (dead robots False)."""
        on = np.sqrt(np.einsum("bm,bm->b", e, e)) > tolerance
        return on[:, None] & s.alive

    def __repr__(self) -> str:
        return f"{type(self).__name__}(gain={self._gain!r})"


def _z(a: np.ndarray) -> np.ndarray:
    """An (n, 2) float64 array as n complex numbers x + iy (a view when ``a`` is C-contiguous)."""
    return np.ascontiguousarray(a).view(np.complex128).reshape(a.shape[0])


def _as_rows(z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_z`: n complex numbers as an (n, 2) float64 array (a view)."""
    return z.view(np.float64).reshape(z.shape[0], 2)


def _colsum(a: np.ndarray) -> complex:
    """``a.sum(axis=0)`` of an (n, 2) float64 array as x + iy, bit for bit (NumPy adds the rows of
    an (n, 2) array one after the other; a complex cumulative sum does the same, much faster)."""
    return complex(np.add.accumulate(_z(a))[-1])


def _zmean(a: np.ndarray) -> complex:
    """``a.mean(axis=0)`` of an (n, 2) float64 array as x + iy, bit for bit (see :func:`_colsum`;
    complex addition and subtraction act on the parts separately, so they are exact too)."""
    n = a.shape[0]
    s = np.add.accumulate(_z(a))[-1]
    return complex(s.real / n, s.imag / n)


def _scale_cols(a: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """``a * [cx, cy]`` for an (n, 2) array, one column at a time (the broadcast over rows of two
    is much slower in NumPy)."""
    out = np.empty(a.shape)
    np.multiply(a[:, 0], cx, out=out[:, 0])
    np.multiply(a[:, 1], cy, out=out[:, 1])
    return out


def _filled(n: int, c: complex) -> np.ndarray:
    """(n, 2) array whose rows are all (c.real, c.imag)."""
    z = np.empty(n, dtype=np.complex128)
    z.fill(c)
    return _as_rows(z)


def _blocks_to_coo(rows: np.ndarray, which=None, row_ids=None):
    """Entries (r, c, v) of row ``row_ids[k]`` holding rows[k] (2,) at vehicle which[k]'s columns
    (defaults: k)."""
    k = rows.shape[0]
    which = np.arange(k) if which is None else np.asarray(which)
    row_ids = np.arange(k) if row_ids is None else np.asarray(row_ids)
    return (np.repeat(row_ids, 2), np.stack([2 * which, 2 * which + 1], axis=1).reshape(-1),
            rows.reshape(-1))


def _blocks_to_dense(rows: np.ndarray, n: int) -> np.ndarray:
    """Dense (n, 2n) matrix with row i holding rows[i] (2,) at columns 2i, 2i+1."""
    J = np.zeros((n, 2 * n))
    idx = np.arange(n)
    J[idx, 2 * idx] = rows[:, 0]
    J[idx, 2 * idx + 1] = rows[:, 1]
    return J


class Barycenter(Task):
    r"""Platoon barycenter (4.1.1): :math:`\sigma_b = \frac{1}{n}\sum_i p_i \in R^2`.

    :math:`J_b = \frac{1}{n}[I_2 \dots I_2]`; :math:`J_b^\dagger` stacks identities (4.1), so the task
    velocity moves every robot by the same vector, and the null-space projector (4.2) subtracts the
    mean velocity. Never singular, so no damping is applied. ``sigma_d`` has shape (2,).
    """

    def _prepare(self, p):
        return _Deviation(p)

    def _prepare_shared(self, p, shared):
        return _deviation(p, shared)

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return np.array([s.mean.real, s.mean.imag])

    def _pinv(self, s, x):
        return _filled(s.n, complex(x[0], x[1]))

    def _null(self, s, v):
        return _as_rows(_z(v) - _zmean(v))

    def _jacobian(self, s):
        return np.tile(np.eye(2), s.n) / s.n

    # batches: the state is the shared _Batch itself
    def _prepare_b(self, p, alive, shared):
        return _batch(p, alive, shared)

    def _m_b(self, s):
        return 2

    def _rows_b(self, s):
        return s.rows_env(2)

    def _value_b(self, s):
        return s.mean.view(np.float64).reshape(s.B, 2).copy()

    def _pinv_b(self, s, x):
        xz = _bz(x.reshape(s.B, 1, 2))
        v = np.empty((s.B, s.n), dtype=np.complex128)
        v[...] = xz
        return _bf(s.masked(v))

    def _null_b(self, s, v):
        vz = _bz(v)
        out = vz - s.mean_of(vz)[:, None]
        return _bf(out if s.full else np.where(s.alive, out, vz))


class _Deviation:
    """Shared geometry of the barycenter and spread tasks: the barycenter ``mean`` (x + iy) and
    the deviations ``d`` (n, 2) from it (computed on first use)."""

    __slots__ = ("n", "mean", "_p", "_d")

    def __init__(self, p):
        self.n = p.shape[0]
        self.mean = _zmean(p)
        self._p, self._d = p, None

    @property
    def d(self) -> np.ndarray:
        if self._d is None:
            self._d = _as_rows(_z(self._p) - self.mean)
        return self._d


def _deviation(p, shared: dict) -> _Deviation:
    """The :class:`_Deviation` of ``p``, computed once per composition (see ``_prepare_shared``)."""
    dev = shared.get(_Deviation)
    if dev is None:
        dev = shared[_Deviation] = _Deviation(p)
    return dev


class _Batch:
    """Bookkeeping and deviation geometry of a batch p (B, n, 2) with ``alive`` (B, n).

    One per stack evaluation (``shared[_Batch]``, the batched :func:`_deviation`). Positions are
    held as (B, n) complex x + iy (``z``), as the single path does with :func:`_z`: NumPy's
    broadcasts over a trailing axis of two are slow, complex ones are not. ``count`` is the number
    of robots of each env (float), ``cnt`` the same with 1 for an empty env (so that every
    division stays finite), ``full`` whether every robot of every env is alive, ``nonempty``
    whether every env has a robot. The barycenter ``mean`` (B,) complex and the deviations ``d``
    (B, n) complex (0 in dead slots) are computed on first use, in the single path's order of
    additions (robot after robot), so they equal it bit for bit.
    """

    __slots__ = ("B", "n", "alive", "count", "cnt", "full", "nonempty", "p", "z", "_mean", "_d")

    def __init__(self, p, alive):
        self.B, self.n = B, n = p.shape[0], p.shape[1]
        self.p, self.alive = p, alive
        self.z = _bz(p)
        self.full = bool(alive.all())
        self.count = np.full(B, float(n)) if self.full else alive @ np.ones(n)
        self.nonempty = self.full or bool(self.count.min() > 0)
        self.cnt = self.count if self.nonempty else np.maximum(self.count, 1.0)
        self._mean = self._d = None

    def masked(self, z: np.ndarray) -> np.ndarray:
        """(B, n) complex ``z`` with the dead slots set to 0 (``z`` itself when all are alive)."""
        return z if self.full else np.where(self.alive, z, 0.0)

    def mean_of(self, z: np.ndarray) -> np.ndarray:
        """Mean over the alive robots of each env of (B, n) complex ``z``, (B,) complex.

        0 for an empty env; robot after robot, as :func:`_zmean` (adding a dead slot's 0.0 is
        exact, so the floats are the single path's).
        """
        return _zdiv(_zsum(self.masked(z)), self.cnt)

    @property
    def mean(self) -> np.ndarray:
        if self._mean is None:
            self._mean = self.mean_of(self.z)
        return self._mean

    @property
    def d(self) -> np.ndarray:
        if self._d is None:
            self._d = self.masked(self.z - self.mean[:, None])
        return self._d

    def rows_env(self, m: int):
        """Existing-row mask of an aggregate task with m rows: all, unless an env is empty."""
        return None if self.nonempty else np.broadcast_to(self.count[:, None] > 0, (self.B, m))

    def rows_robot(self, k: int):
        """Existing-row mask of a task with k rows per robot (robot-major)."""
        return None if self.full else np.repeat(self.alive, k, axis=1)


def _batch(p, alive, shared: dict) -> _Batch:
    """The :class:`_Batch` of ``(p, alive)``, built once per composition."""
    g = shared.get(_Batch)
    if g is None:
        g = shared[_Batch] = _Batch(p, alive)
    return g


class _BState:
    """A task's state on a batch: the shared geometry ``g`` and the task's own arrays."""

    def __init__(self, g: _Batch, **arrays):
        self.B, self.n, self.alive, self.g = g.B, g.n, g.alive, g
        self.__dict__.update(arrays)


def _bz(a: np.ndarray) -> np.ndarray:
    """A (B, n, 2) float64 array as (B, n) complex x + iy (a view when C-contiguous)."""
    a = np.ascontiguousarray(a)
    return a.view(np.complex128).reshape(a.shape[0], a.shape[1])


def _bf(z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_bz`: (B, n) complex as a (B, n, 2) float64 array (a view)."""
    return z.view(np.float64).reshape(z.shape[0], z.shape[1], 2)


def _zsum(z: np.ndarray) -> np.ndarray:
    """Sum over the robots of (B, n) complex ``z``, (B,), robot after robot as :func:`_colsum`.

    The rows of the contiguous (n, B) transpose are added one after the other; a single env is
    accumulated instead (NumPy would sum one contiguous row pairwise).
    """
    if z.shape[0] == 1:
        return np.add.accumulate(z, axis=1)[:, -1]
    return np.add.reduce(np.ascontiguousarray(z.T), axis=0)


def _zdiv(z: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Complex ``z`` divided by float ``c`` part by part.

    NumPy's complex / float is a complex division, which does not always round as x / c, y / c.
    """
    out = np.empty(z.shape, dtype=np.complex128)
    np.divide(z.real, c, out=out.real)
    np.divide(z.imag, c, out=out.imag)
    return out


def _zdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per robot x_a x_b + y_a y_b of (B, n) complex ``a`` and ``b``, (B, n) float.

    The same two-term sum as the single path's ``einsum("ij,ij->i")``.
    """
    out = a.real * b.real
    out += a.imag * b.imag
    return out


def _env_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per env sum over robots and axes of a * b for (B, n) complex ``a``, ``b``, (B,) float."""
    B = a.shape[0]
    return np.einsum("bi,bi->b", a.view(np.float64).reshape(B, -1),
                     b.view(np.float64).reshape(B, -1))


def _scale_parts(z: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
    """(B, n) complex ``z`` with its x parts scaled by ``cx`` (B,) and y parts by ``cy``."""
    out = np.empty(z.shape, dtype=np.complex128)
    np.multiply(z.real, cx[:, None], out=out.real)
    np.multiply(z.imag, cy[:, None], out=out.imag)
    return out


def _batch_x(x: np.ndarray, B: int, n: int) -> np.ndarray:
    """(B, 2n) row values as (B, n) complex, one per robot."""
    return _bz(x.reshape(B, n, 2))


class _AxisDeviation:
    """Deviations with the per-axis sums of squares and damped inverses of AxisVariance."""

    __slots__ = ("n", "d", "sqx", "sqy", "invx", "invy")


class Variance(Task):
    r"""Mono-dimensional platoon variance (4.4): :math:`\sigma_v = \frac1n\sum_i |p_i - \bar p|^2`.

    Jacobian: :math:`J_v = \frac{2}{n}[\dots (p_i - \bar p)^T \dots]`. **Erratum**: the thesis
    prints the factor as :math:`2(n-1)/n^2` in (4.5) (and its inverse in (4.6)); the exact
    derivative, checked by finite differences, is :math:`2/n` (the barycenter's dependence on
    :math:`p_i` cancels because :math:`\sum_i (p_i - \bar p) = 0`). This class uses 2/n.
    The closed-form pseudo-inverse is :math:`J_v^T / |J_v|^2`, damped near zero spread.
    ``sigma_d`` has shape (1,) or is a scalar, in m^2.
    """

    scalar_sigma_ok = True

    def _prepare(self, p):
        return _Deviation(p)

    def _prepare_shared(self, p, shared):
        return _deviation(p, shared)

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return np.array([np.einsum("ij,ij->", s.d, s.d) / s.n])

    def _row_sq(self, s):
        return (2.0 / s.n) ** 2 * np.einsum("ij,ij->", s.d, s.d)

    def _pinv(self, s, x):
        return s.d * ((2.0 / s.n) * x[0] * self._inv_sq(self._row_sq(s)))

    def _null(self, s, v):
        jv = (2.0 / s.n) * np.einsum("ij,ij->", s.d, v)
        return v - s.d * ((2.0 / s.n) * jv * self._inv_sq(self._row_sq(s)))

    def _jacobian(self, s):
        return (2.0 / s.n) * s.d.reshape(1, -1)

    # batches: S = sum |d_i|^2 per env, k = 2 / n, inv = damped 1 / (k^2 S)
    def _prepare_b(self, p, alive, shared):
        g = _batch(p, alive, shared)
        S = _env_dot(g.d, g.d)
        k = 2.0 / g.cnt
        return _BState(g, S=S, k=k, inv=self._inv_sq_b(k**2 * S))

    def _m_b(self, s):
        return 1

    def _rows_b(self, s):
        return s.g.rows_env(1)

    def _value_b(self, s):
        return (s.S / s.g.cnt)[:, None]

    def _pinv_b(self, s, x):
        return _bf(s.g.d * ((s.k * x[:, 0]) * s.inv)[:, None])

    def _null_b(self, s, v):
        vz = _bz(v)
        jv = s.k * _env_dot(s.g.d, vz)
        return _bf(vz - s.g.d * ((s.k * jv) * s.inv)[:, None])


class AxisVariance(Task):
    r"""Per-axis platoon variance (4.7 in the plane): :math:`\sigma_v = \frac1n \sum_i
    [(x_i - \bar x)^2, (y_i - \bar y)^2]`.

    The two Jacobian rows, :math:`\frac2n (x_i - \bar x)` on the x columns and
    :math:`\frac2n (y_i - \bar y)` on the y columns, are orthogonal, so the pseudo-inverse (4.9)
    is row-wise. **Erratum** as for :class:`Variance`: (4.8) prints :math:`2(n-1)/n^2`; the exact
    factor used here is :math:`2/n`. Each row is damped near zero spread on its axis.
    ``sigma_d`` has shape (2,), in m^2.
    """

    def _prepare(self, p):
        return self._prepare_shared(p, {})

    def _prepare_shared(self, p, shared):
        dev = _deviation(p, shared)
        s = _AxisDeviation()
        s.n, s.d = n, d = dev.n, dev.d
        sq = _colsum(d * d)
        s.sqx, s.sqy = sq.real, sq.imag
        k2 = (2.0 / n) ** 2
        s.invx, s.invy = self._inv_sq_scalar(k2 * sq.real), self._inv_sq_scalar(k2 * sq.imag)
        return s

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return np.array([s.sqx / s.n, s.sqy / s.n])

    def _pinv(self, s, x):
        k = 2.0 / s.n
        return _scale_cols(s.d, k * float(x[0]) * s.invx, k * float(x[1]) * s.invy)

    def _null(self, s, v):
        k = 2.0 / s.n
        jv = _colsum(s.d * v)
        jx, jy = k * jv.real, k * jv.imag
        return v - _scale_cols(s.d, k * jx * s.invx, k * jy * s.invy)

    def _jacobian(self, s):
        J = np.zeros((2, 2 * s.n))
        J[0, 0::2] = (2.0 / s.n) * s.d[:, 0]
        J[1, 1::2] = (2.0 / s.n) * s.d[:, 1]
        return J

    # batches: sq (B,) complex, the per-axis sums of squares as x + iy; k = 2 / n (B,); invx,
    # invy (B,) damped
    def _prepare_b(self, p, alive, shared):
        g = _batch(p, alive, shared)
        dF = _bf(g.d)
        sq = _zsum(_bz(dF * dF))
        k = 2.0 / g.cnt
        k2 = k**2
        return _BState(g, sq=sq, k=k, invx=self._inv_sq_b(k2 * sq.real),
                       invy=self._inv_sq_b(k2 * sq.imag))

    def _m_b(self, s):
        return 2

    def _rows_b(self, s):
        return s.g.rows_env(2)

    def _value_b(self, s):
        out = np.empty((s.B, 2))
        np.divide(s.sq.real, s.g.cnt, out=out[:, 0])
        np.divide(s.sq.imag, s.g.cnt, out=out[:, 1])
        return out

    def _pinv_b(self, s, x):
        k = s.k
        return _bf(_scale_parts(s.g.d, (k * x[:, 0]) * s.invx, (k * x[:, 1]) * s.invy))

    def _null_b(self, s, v):
        vz = _bz(v)
        d = s.g.d
        j = _zsum(_bz(_bf(d) * v))
        k = s.k
        jx, jy = k * j.real, k * j.imag
        return _bf(vz - _scale_parts(d, (k * jx) * s.invx, (k * jy) * s.invy))


class _TwoRowsPerRobot:
    """Batched row slots of the tasks with two rows per robot (rigid formation, move to goal):
    slot i holds robot i's two rows, missing when it is dead."""

    def _prepare_b(self, p, alive, shared):
        return _batch(p, alive, shared)

    def _m_b(self, s):
        return 2 * s.n

    def _rows_b(self, s):
        return s.rows_robot(2)


class RigidFormation(_TwoRowsPerRobot, Task):
    r"""Rigid formation relative to the barycenter (4.1.4): :math:`\sigma_f = [p_i - \bar p]_i \in R^{2n}`.

    :math:`J_f = (I_n - \frac1n 1 1^T) \otimes I_2` (4.11-4.12) is symmetric and idempotent, so
    :math:`J_f^\dagger = J_f`: the task velocity is the centred gain-scaled error and the null-space
    projector keeps only the common (mean) velocity. ``sigma_d`` holds the desired offsets from the
    barycenter, flattened to (2n,) (an (n, 2) array is accepted).
    """

    def _prepare(self, p):
        return _Deviation(p)

    def _prepare_shared(self, p, shared):
        return _deviation(p, shared)

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return s.d.reshape(-1)

    def _pinv(self, s, x):
        x = x.reshape(s.n, 2)
        return _as_rows(_z(x) - _zmean(x))

    def _null(self, s, v):
        return _filled(s.n, _zmean(v))

    def _jacobian(self, s):
        n = s.n
        return np.kron(np.eye(n) - np.full((n, n), 1.0 / n), np.eye(2))

    def null_basis(self, p: ArrayLike) -> np.ndarray:
        """The common translations, (2n, 2) orthonormal: N(J_f) = span(1 (x) I_2) / sqrt(n)."""
        n = as_positions(p).shape[0]
        return np.tile(np.eye(2), (n, 1)) / np.sqrt(n)

    def _value_b(self, s):
        return s.d.view(np.float64).reshape(s.B, 2 * s.n).copy()

    def _pinv_b(self, s, x):
        xz = s.masked(_batch_x(x, s.B, s.n))
        return _bf(s.masked(xz - s.mean_of(xz)[:, None]))

    def _null_b(self, s, v):
        vz = _bz(v)
        c = np.empty((s.B, s.n), dtype=np.complex128)
        c[...] = s.mean_of(vz)[:, None]
        return _bf(c if s.full else np.where(s.alive, c, vz))


def _as_center(c, name: str) -> np.ndarray:
    a = np.asarray(c, dtype=np.float64)
    if a.shape != (2,):
        raise TaskDefinitionError(f"{name}: expected a point of shape (2,) in m, got {a.shape}")
    if not np.isfinite(a).all():
        raise TaskDefinitionError(f"{name}: contains NaN or inf")
    return a.copy()


class _PerEnvPoints:
    """Stands in for a task's (2,) point while one point per env (B, 2) is set.

    The single path subtracts its point from (n, 2) positions, which then raises a clear error
    instead of broadcasting (B, 2) against (n, 2).
    """

    __array_ufunc__ = None  # ndarray - self defers to __rsub__
    __slots__ = ("k", "name")

    def __init__(self, k: int, name: str):
        self.k, self.name = k, name

    def _single(self, other):
        raise InvalidInput(f"{self.name}: {self.k} per-env points (B, 2) apply to a batch "
                           f"p (B, n, 2) only; set a (2,) point to evaluate a single "
                           f"configuration (n, 2)")

    __sub__ = __rsub__ = _single


def _as_points_or_point(c, name: str):
    """(single-path point, per-env points or None) of a (2,) point or a (B, 2) array."""
    a = np.asarray(c, dtype=np.float64)
    if a.ndim == 2 and a.shape[1] == 2 and a.shape[0] >= 1:
        if not np.isfinite(a).all():
            raise TaskDefinitionError(f"{name}: contains NaN or inf")
        return _PerEnvPoints(a.shape[0], name), a.copy()
    if a.shape != (2,):
        raise TaskDefinitionError(f"{name}: expected a point of shape (2,) in m, or one point per "
                                  f"env (B, 2) for batches, got {a.shape}")
    return _as_center(a, name), None


def _point_property(name: str, doc: str) -> property:
    """The reference point ``name`` of a task (Circle's centre, the escort's target): a (2,) point,
    or one per env (B, 2) for batches, kept as ``_<name>`` (single path) and ``_<name>_b``."""
    single, per_env = f"_{name}", f"_{name}_b"

    def get(self) -> np.ndarray:
        b = getattr(self, per_env)
        return getattr(self, single) if b is None else b

    def put(self, c: ArrayLike) -> None:
        a, b = _as_points_or_point(c, name)
        setattr(self, single, a)
        setattr(self, per_env, b)

    return property(get, put, doc=doc)


def _batch_point(point, per_env, B: int, name: str):
    """The task's point for a batch of B envs as x + iy: a complex, or (B, 1) complex per env."""
    if per_env is None:
        return complex(point[0], point[1])
    if per_env.shape[0] != B:
        raise InvalidInput(f"{name}: {per_env.shape[0]} per-env points (B, 2) but the batch has "
                           f"B = {B} envs")
    return _bz(per_env.reshape(B, 1, 2))


class _RowBlocks:
    """Geometry of tasks with one row per vehicle, row i = d_i^T on vehicle i's columns."""

    __slots__ = ("n", "d", "s2")

    def __init__(self, d):
        self.n = d.shape[0]
        self.d = d
        self.s2 = np.einsum("ij,ij->i", d, d)


class Circle(Task):
    r"""Keep each robot on a circle around ``center`` (4.14-4.19, the planar sphere task).

    :math:`\sigma_{s,i} = \frac12 |p_i - c|^2`, so ``sigma_d`` is :math:`r^2/2` per robot, shape (n,)
    (a scalar is broadcast; see :meth:`sigma_d_for_radius`). :math:`J_s = \mathrm{blkdiag}((p_i -
    c)^T)` (4.16) with the row-wise pseudo-inverse (4.17); a robot at the centre gets a damped, zero
    row. ``center`` may be moved between calls (e.g. an escorted target).
    """

    scalar_sigma_ok = True
    per_vehicle = True

    def __init__(self, center: ArrayLike = (0.0, 0.0), gain: ArrayLike = 1.0, **kwargs: Any):
        super().__init__(gain, **kwargs)
        self.center = center

    center = _point_property(
        "center", "Circle centre c, (2,) in m, or one per env (B, 2) for batches (set by copy).")

    @staticmethod
    def sigma_d_for_radius(radius: float, n: int) -> np.ndarray:
        """sigma_d = r^2 / 2 for every robot (4.19), shape (n,)."""
        return np.full(n, 0.5 * float(radius) ** 2)

    def _prepare(self, p):
        return _RowBlocks(p - self._center)

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return 0.5 * s.s2

    def _pinv(self, s, x):
        return s.d * (x * self._inv_sq(s.s2))[:, None]

    def _null(self, s, v):
        return v - s.d * (np.einsum("ij,ij->i", s.d, v) * self._inv_sq(s.s2))[:, None]

    def _jacobian(self, s):
        return _blocks_to_dense(s.d, s.n)

    def _coo(self, s, exact):
        return (*_blocks_to_coo(s.d), s.n)

    def _active_vehicles(self, s, e, tolerance):
        return np.abs(e) > tolerance

    # batches: d (B, n) complex = p - c (0 for dead robots), s2 = |d_i|^2, inv damped 1 / s2
    def _prepare_b(self, p, alive, shared):
        g = _batch(p, alive, shared)
        d = g.masked(g.z - _batch_point(self._center, self._center_b, g.B, "center"))
        s2 = _zdot(d, d)
        return _BState(g, d=d, s2=s2, inv=self._inv_sq_b(s2))

    def _m_b(self, s):
        return s.n

    def _rows_b(self, s):
        return s.g.rows_robot(1)

    def _value_b(self, s):
        return 0.5 * s.s2

    def _pinv_b(self, s, x):
        return _bf(s.d * (x * s.inv))

    def _null_b(self, s, v):
        vz = _bz(v)
        return _bf(vz - s.d * (_zdot(s.d, vz) * s.inv))

    def _active_vehicles_b(self, s, e, tolerance):
        return (np.abs(e) > tolerance) & s.alive


def _cycled(a: np.ndarray, shift: int) -> np.ndarray:
    """``np.roll(a, shift, axis=0)`` for shift = +1 or -1, a copy (without roll's Python
    overhead); the environments use it too (``envs.core.geometry.roll_rows``)."""
    return np.concatenate((a[-1:], a[:-1]) if shift == 1 else (a[1:], a[:1]))


class _PerimeterState:
    __slots__ = ("n", "row", "length")

    def __init__(self, n, row, length):
        self.n, self.row, self.length = n, row, length


def _polygon_b(g, target, target_b):
    """The polygon of each env's alive robots in angle order around the target (the dead sort
    last), for :class:`Perimeter` and :class:`Sides` on a batch ``g``.

    Returns ``order`` (B, n) the robots by angle, ``j`` = arange(n), ``k`` (B, 1) the corners
    (at least 1), ``prev`` = (j - 1) % k, ``corner`` (B, n) j < count, the side lengths
    |p_kj - p_kj-1| (B, n) (0 past the corners) and their unit vectors ``u`` (B, n) complex."""
    B, n = g.B, g.n
    rel = g.z - _batch_point(target, target_b, B, "target")
    ang = np.arctan2(rel.imag, rel.real)
    if not g.full:
        ang = np.where(g.alive, ang, np.inf)
    order = np.argsort(ang, axis=1, kind="stable")  # alive robots first, by angle
    q = np.take_along_axis(g.z, order, axis=1)
    j = np.arange(n)
    k = np.maximum(g.count.astype(np.intp)[:, None], 1)  # env b's polygon: count[b] corners
    prev = (j - 1) % k
    corner = j < g.count[:, None]
    side = q - np.take_along_axis(q, prev, axis=1)  # side_j = p_kj - p_kj-1
    if not g.full:
        side = np.where(corner, side, 0.0)
    length = np.sqrt(_zdot(side, side))
    u = np.zeros((B, n), dtype=np.complex128)
    pos = length > 0
    np.divide(side.real, length, out=u.real, where=pos)
    np.divide(side.imag, length, out=u.imag, where=pos)
    return order, j, k, prev, corner, length, u


class Perimeter(Task):
    r"""Perimeter of the polygon of the robots ordered by angle around ``target`` (escort, 4.1.6).

    The order ``k`` (4.20) sorts the robots by their angle around the target and changes as they
    move; no slot is assigned in advance. **Erratum**: (4.20) defines :math:`\sigma_p` as half the sum
    of squared sides (an area-like m^2 quantity) while (4.23) sets :math:`\sigma_{p,d} = n l`, a
    length. This class makes the pair consistent by taking the *true perimeter*,
    :math:`\sigma_p = \sum_j |p_{k_j} - p_{k_{j-1}}|` (m), so ``sigma_d = n * l`` (4.23) or
    :math:`2 n r \cos(\pi/2 - \pi/n)` (4.24) apply as printed. Its Jacobian row for robot
    :math:`k_j` is :math:`u_{j} - u_{j+1}`, :math:`u_j` the unit vector of side
    :math:`p_{k_j} - p_{k_{j-1}}`; coincident neighbours contribute 0 (damped). Value shape (1,);
    defined from n = 2 (for n = 2 the two "sides" are the same segment twice).
    """

    scalar_sigma_ok = True

    def __init__(self, target: ArrayLike = (0.0, 0.0), gain: ArrayLike = 1.0, **kwargs: Any):
        super().__init__(gain, **kwargs)
        self.target = target

    target = _point_property(
        "target", "Point the robots are ordered around, (2,) in m, or one per env (B, 2) (set by "
        "copy).")

    @staticmethod
    def sigma_d_for_window(window: float, n: int) -> np.ndarray:
        """sigma_p,d = n l (4.23) for escape window ``l`` in m."""
        return np.array([n * float(window)])

    def _prepare(self, p):
        n = p.shape[0]
        rel = p - self._target
        order = np.argsort(np.arctan2(rel[:, 1], rel[:, 0]), kind="stable")
        q = p[order]
        side = q - _cycled(q, 1)  # side_j = p_kj - p_kj-1
        length = np.sqrt(np.einsum("ij,ij->i", side, side))
        u = np.divide(side, length[:, None], out=np.zeros_like(side), where=length[:, None] > 0)
        row_sorted = u - _cycled(u, -1)  # u_j - u_{j+1}
        row = np.empty_like(p)
        row[order] = row_sorted
        return _PerimeterState(n, row, float(length.sum()))

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return np.array([s.length])

    def _pinv(self, s, x):
        row = s.row
        return row * (x[0] * self._inv_sq(np.einsum("ij,ij->", row, row)))

    def _null(self, s, v):
        row = s.row
        jv = np.einsum("ij,ij->", row, v)
        return v - row * (jv * self._inv_sq(np.einsum("ij,ij->", row, row)))

    def _jacobian(self, s):
        return s.row.reshape(1, -1).copy()

    # batches: each env's polygon joins its alive robots in angle order (the dead sort last)
    def _prepare_b(self, p, alive, shared):
        g = _batch(p, alive, shared)
        B, n = g.B, g.n
        order, j, k, prev, corner, length, u = _polygon_b(g, self._target, self._target_b)
        row_sorted = u - np.take_along_axis(u, (j + 1) % k, axis=1)  # u_j - u_j+1
        if not g.full:
            row_sorted = np.where(corner, row_sorted, 0.0)
        row = np.empty_like(row_sorted)
        np.put_along_axis(row, order, row_sorted, axis=1)
        inv = self._inv_sq_b(_env_dot(row, row))
        return _BState(g, row=row, length=length.sum(axis=1), inv=inv)

    def _m_b(self, s):
        return 1

    def _rows_b(self, s):
        return s.g.rows_env(1)

    def _value_b(self, s):
        return s.length[:, None].copy()

    def _pinv_b(self, s, x):
        return _bf(s.row * (x[:, 0] * s.inv)[:, None])

    def _null_b(self, s, v):
        vz = _bz(v)
        jv = _env_dot(s.row, vz)
        return _bf(vz - s.row * (jv * s.inv)[:, None])


class Sides(Task):
    r"""Each side of the polygon of the robots ordered by angle around ``target`` (escort window).

    One row per robot: :math:`\sigma_i = |p_i - p_{\pi(i)}|`, :math:`\pi(i)` the robot before
    robot i in angle order around the target (as :class:`Perimeter` orders them), so ``sigma_d``
    is the escape window ``l`` for every row (a scalar is broadcast). Unlike the perimeter, whose
    gradient vanishes at the regular polygon (an extremum of the total length for a given radius),
    every side is driven to ``l`` directly, so the convergence is first order.

    Row i is :math:`u_i^T` on robot i's columns and :math:`-u_i^T` on robot :math:`\pi(i)`'s,
    :math:`u_i` the unit vector of the side. In angle order, :math:`J J^T` is cyclic tridiagonal
    (2 on the diagonal, :math:`-u_j \cdot u_{j-1}` between consecutive sides), so the
    pseudo-inverse :math:`J^T (J J^T)^{-1}` is one O(n) bordered LDL^T solve; a pivot below
    ``damping_eps**2`` gets the variable damping of the module docstring (each pivot is at least
    the smallest eigenvalue of :math:`J J^T`, so away from singularities the solve is exact).
    Singular at coincident robots (a zero row) and collinear polygons. Value shape (n,); for n = 2
    both rows are the same segment.
    """

    scalar_sigma_ok = True

    def __init__(self, target: ArrayLike = (0.0, 0.0), gain: ArrayLike = 1.0, **kwargs: Any):
        super().__init__(gain, **kwargs)
        self.target = target

    target = _point_property(
        "target", "Point the robots are ordered around, (2,) in m, or one per env (B, 2) (set by "
        "copy).")

    @staticmethod
    def sigma_d_for_window(window: float, n: int) -> np.ndarray:
        """sigma_d = l for every side, shape (n,)."""
        return np.full(n, float(window))

    # the single path is the batch of one env (the same floats)
    def _prepare(self, p):
        return self._prepare_b(p[None], np.ones((1, p.shape[0]), dtype=bool), {})

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return self._value_b(s)[0]

    def _pinv(self, s, x):
        return self._pinv_b(s, x[None]).reshape(s.n, 2).copy()

    def _null(self, s, v):
        return self._null_b(s, np.ascontiguousarray(v)[None]).reshape(s.n, 2).copy()

    def _edges(self, s):
        """(head robot, tail robot, u (2,)) of every side of the single env."""
        k = int(s.k[0, 0])
        order = s.order[0]
        m = int(s.g.count[0])
        for j in range(m):
            yield order[j], order[(j - 1) % k], (s.u[0, j].real, s.u[0, j].imag)

    def _jacobian(self, s):
        J = np.zeros((s.n, 2 * s.n))
        for h, t, (ux, uy) in self._edges(s):
            J[h, 2 * h:2 * h + 2] += (ux, uy)
            J[h, 2 * t:2 * t + 2] -= (ux, uy)
        return J

    def _coo(self, s, exact):
        r, c, v = [], [], []
        for h, t, (ux, uy) in self._edges(s):
            if h == t:  # one robot: the side is 0
                continue
            r += [h] * 4
            c += [2 * h, 2 * h + 1, 2 * t, 2 * t + 1]
            v += [ux, uy, -ux, -uy]
        return np.array(r, dtype=np.intp), np.array(c, dtype=np.intp), np.array(v), s.n

    # batches: each env's polygon joins its alive robots in angle order (the dead sort last).
    # The solve runs in "slots": corners 0..k-2 at slots 0..k-2, the last corner at slot n-1 (the
    # border of the cyclic system), the n - k missing rows at slots k-1..n-2 (decoupled, 0).
    def _prepare_b(self, p, alive, shared):
        g = _batch(p, alive, shared)
        B, n = g.B, g.n
        order, j, k, prev, corner, length, u = _polygon_b(g, self._target, self._target_b)
        cnt = g.count.astype(np.intp)[:, None]
        nxt = (j + 1) % k
        a = 2.0 * _zdot(u, u)  # |row_j|^2: 2, or 0 for a zero side
        b = -_zdot(u, np.take_along_axis(u, prev, axis=1))  # (J J^T)_{j, j-1}
        slot = np.where(j < k - 1, j, np.where(j == k - 1, n - 1, j - 1))
        A = np.ones((B, n))
        np.put_along_axis(A, slot, np.where(corner, a, 1.0), axis=1)
        # chain couplings C_s between slots s, s + 1 (corners s + 1 <= k - 2), border W_s to n - 1
        C = np.where(j[1:] <= k - 2, b[:, 1:], 0.0) if n > 1 else np.zeros((B, 0))
        W = np.zeros((B, max(n - 1, 0)))
        if n > 1:
            two = cnt[:, 0] >= 2
            W[:, 0] += np.where(two, b[:, 0], 0.0)
            last = np.take_along_axis(b, np.maximum(k - 1, 0), axis=1)[:, 0]
            rows = np.flatnonzero(two)
            W[rows, (k[rows, 0] - 2)] += last[rows]
        # bordered LDL^T with damped pivots (O(n)): multipliers F, border G, damped 1 / pivots
        inv = np.empty((B, n))
        F, G = np.zeros_like(C), np.zeros_like(W)
        D, dlast = A.copy(), A[:, n - 1].copy()
        for s_ in range(n - 1):
            inv[:, s_] = self._inv_sq_b(D[:, s_])
            G[:, s_] = W[:, s_] * inv[:, s_]
            dlast -= W[:, s_] * G[:, s_]
            if s_ < n - 2:
                F[:, s_] = C[:, s_] * inv[:, s_]
                D[:, s_ + 1] -= C[:, s_] * F[:, s_]
                W[:, s_ + 1] -= F[:, s_] * W[:, s_]
        inv[:, n - 1] = self._inv_sq_b(np.maximum(dlast, 0.0))
        length_r = np.zeros((B, n))
        np.put_along_axis(length_r, order, length, axis=1)
        # flat indices of the (B, n) gathers of the solves (take_along_axis costs more at n = 6)
        off = (np.arange(B) * n)[:, None]
        fo = (order + off).ravel()
        return _BState(g, order=order, k=k, prev=prev, nxt=nxt, corner=corner, u=u,
                       slot=slot, C=C, W=W, F=F, G=G, inv=inv, length=length_r, fo=fo,
                       fp=fo[(prev + off).ravel()], fn=(nxt + off).ravel(),
                       fs=(slot + off).ravel())

    def _m_b(self, s):
        return s.n

    def _rows_b(self, s):
        return s.g.rows_robot(1)

    def _value_b(self, s):
        return s.length.copy()

    def _solve(self, s, x):
        """(J J^T)^{-1} x for x (B, n) in angle order, the same order out (0 past the corners)."""
        n = s.n
        y = np.empty(x.size)
        y[s.fs] = np.where(s.corner, x, 0.0).ravel()
        y = y.reshape(x.shape)
        for j in range(n - 1):
            y[:, n - 1] -= s.G[:, j] * y[:, j]
            if j < n - 2:
                y[:, j + 1] -= s.F[:, j] * y[:, j]
        z = np.empty_like(y)
        z[:, n - 1] = y[:, n - 1] * s.inv[:, n - 1]
        for j in range(n - 2, -1, -1):
            r = y[:, j] - s.W[:, j] * z[:, n - 1]
            if j < n - 2:
                r -= s.C[:, j] * z[:, j + 1]
            z[:, j] = r * s.inv[:, j]
        return np.where(s.corner, z.ravel()[s.fs].reshape(z.shape), 0.0)

    def _jt(self, s, z):
        """J^T z for z (B, n) in angle order: robot k_j gets z_j u_j - z_j+1 u_j+1."""
        w = z * s.u
        out = np.where(s.corner, w - w.ravel()[s.fn].reshape(w.shape), 0.0)
        v = np.empty(out.size, dtype=np.complex128)
        v[s.fo] = out.ravel()
        return v.reshape(out.shape)

    def _pinv_b(self, s, x):
        xs = np.ascontiguousarray(x, dtype=np.float64).ravel()[s.fo].reshape(s.B, s.n)
        return _bf(self._jt(s, self._solve(s, xs)))

    def _null_b(self, s, v):
        vz = _bz(v)
        flat = vz.ravel()
        jv = _zdot(s.u, (flat[s.fo] - flat[s.fp]).reshape(vz.shape))
        return _bf(vz - self._jt(s, self._solve(s, np.where(s.corner, jv, 0.0))))


class MoveToGoal(_TwoRowsPerRobot, Task):
    r"""Move to goal (3.4.2): :math:`\sigma = p`, :math:`J = I`, so :math:`v = \dot p_d + \Lambda(p_d - p)`.

    Written for the single robot of chapter 3 (n = 1, value (2,)); for n robots it is the stacked
    per-robot goal task (value (2n,), ``sigma_d`` the goals as (n, 2) or (2n,)). Full rank: its null
    space is empty, so it subsumes any lower-priority task.
    """

    per_vehicle = True

    def _prepare(self, p):
        return p

    @staticmethod
    def _n(p):
        return p.shape[0]

    def _value(self, p):
        return p.reshape(-1).copy()

    def _pinv(self, p, x):
        return x.reshape(p.shape).copy()

    def _null(self, p, v):
        return np.zeros_like(v)

    def _jacobian(self, p):
        return np.eye(p.size)

    def null_basis(self, p: ArrayLike) -> np.ndarray:
        """J = I: the null space is {0}, basis (2n, 0)."""
        return np.zeros((as_positions(p).size, 0))

    def _active_vehicles(self, p, e, tolerance):
        return np.linalg.norm(e.reshape(-1, 2), axis=1) > tolerance

    def _value_b(self, s):
        return s.masked(s.z).view(np.float64).reshape(s.B, 2 * s.n).copy()

    def _pinv_b(self, s, x):
        return _bf(s.masked(_batch_x(x, s.B, s.n)).copy())

    def _null_b(self, s, v):
        return np.zeros_like(v) if s.full else _bf(np.where(s.alive, 0.0, _bz(v)))

    def _active_vehicles_b(self, s, e, tolerance):
        e = e.reshape(s.B, s.n, 2)
        return (np.sqrt(e[:, :, 0] * e[:, :, 0] + e[:, :, 1] * e[:, :, 1]) > tolerance) & s.alive
