r"""Projection onto the intersection of several tasks' null spaces (the augmented-Jacobian projector).

For tasks 1..k with Jacobians :math:`J_1, \dots, J_k`, the augmented Jacobian is
:math:`J_A = [J_1; \dots; J_k]` and its projector :math:`N_A = I - J_A^\dagger J_A` maps a velocity
onto :math:`N(J_1) \cap \dots \cap N(J_k)` (thesis 3.2, the augmented form of the priority
composition). A velocity correction projected by :math:`N_A` changes none of the k task velocities:
:math:`J_i N_A \delta = 0` for every i. This is *not* the nested product :math:`N_1 N_2 \cdots`,
which is not a projector when the null spaces are not orthogonal.

Above 16 robots nothing of size (2n)^2 is built and the rows are split by structure (up to 16
robots one small dense SVD of the (m, 2n) rows is cheaper than the fixed cost of this path):

* *local* rows touch one or two robots (obstacle rows, with the exact cross term of a robot-robot
  row; circle rows). Robots linked by local rows form small clusters (usually single robots); each
  cluster is projected exactly with a small dense SVD, single robots all at once;
* *global* rows touch many robots but are few (barycenter, variance, perimeter): with :math:`P_L`
  the local projector and :math:`A = P_L G^T`, the result is :math:`P_L - A A^\dagger` (exact,
  O(n g^2) for g global rows);
* tasks whose rows span almost everything (rigid formation, move-to-goal) give their null-space
  basis instead (:meth:`~nsb_gym.controllers.tasks.Task.null_basis`), and the other constraints
  are imposed inside that small basis.

The projector is prepared once per configuration (:func:`null_projector`) and applied to any
number of vectors. Rank decisions use singular values below ``rtol`` times the largest (or an absolute 1e-12).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from ._validate import as_alive, as_batch_positions, as_positions, as_velocities
from .errors import InvalidInput
from .manet import ChainConnection
from .escape import TangentEscape
from .obstacle import KIND_ROBOT, ObstacleAvoidance, _ObstacleBatch
from .tasks import (AxisVariance, Barycenter, Circle, MoveToGoal, Perimeter, RigidFormation, Sides,
                    Variance)

__all__ = ["augmented_jacobian", "augmented_null_project", "null_projector", "NullProjector",
           "task_parts", "task_part_of_state", "projector_from_parts", "BatchPart",
           "BatchNullProjector", "batch_task_part", "batch_task_parts",
           "batch_projector_from_parts", "batch_null_projector"]

_LOCAL_MAX_ROBOTS = 2  # rows touching more robots than this are handled as global rows
_DENSE_MAX_ROBOTS = 16  # up to this many robots the rows go through one small dense SVD
_ABS_TOL = 1e-12


def _stack_entries(parts):
    """Concatenate per-task entries [(rows, cols, values, m), ...] with row offsets."""
    rs, cs, vs, m = [], [], [], 0
    for r, c, v, mt in parts:
        rs.append(np.asarray(r) + m)
        cs.append(np.asarray(c))
        vs.append(np.asarray(v, dtype=np.float64))
        m += int(mt)
    if not rs:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0), 0
    r, c, v = np.concatenate(rs), np.concatenate(cs), np.concatenate(vs)
    keep = v != 0
    return r[keep], c[keep], v[keep], m


def _entries(p, tasks, exact=True):
    """Stacked nonzero entries (rows, cols, values, m) of the tasks' Jacobians."""
    return _stack_entries([t.jacobian_entries(p, exact=exact) for t in tasks])


def task_parts(p, tasks):
    """Per task, what the projector needs: ``("basis", B)`` or ``("rows", entries)``; a task is
    active (constrains anything) iff it has a basis or at least one row. One ``_prepare`` each."""
    p = as_positions(p)
    return [task_part_of_state(t, p) for t in tasks]


def task_part_of_state(task, p, state=None):
    """:func:`task_parts` of one task, from ``state`` if it already prepared one at ``p`` (no
    second ``_prepare``; the same result), else preparing it (basis tasks need no state)."""
    b = task.null_basis(p)
    if b is not None:
        return ("basis", b)
    rows = task.jacobian_entries(p, exact=True) if state is None else task._coo(state, True)
    return ("rows", rows)


def projector_from_parts(n, parts, rtol: float = 1e-9, structured=None) -> "NullProjector":
    """:class:`NullProjector` from :func:`task_parts` output (lets a caller reuse the parts).

    ``structured``: None picks the dense SVD for at most 16 robots and the O(n) structured path
    above; True or False forces one (both give the same projector)."""
    bases = [x for kind, x in parts if kind == "basis"]
    rows = _stack_entries([x for kind, x in parts if kind == "rows"])
    return NullProjector(n, rows, bases, float(rtol), structured)


def augmented_jacobian(p, tasks, exact: bool = True):
    """Sparse augmented Jacobian ``[J_1; ...; J_k]`` (CSR, (sum m_i, 2n)) of all the tasks; the exact
    derivatives by default (see :meth:`Task.sparse_jacobian`)."""
    p = as_positions(p)
    r, c, v, m = _entries(p, list(tasks), exact)
    return sparse.csr_array((v, (r, c)), shape=(m, p.size))


def _null_of(M: np.ndarray, rtol: float) -> np.ndarray:
    """Orthonormal basis of the null space of a small dense M (r, q): (q, q')."""
    q = M.shape[1]
    if M.shape[0] == 0 or q == 0:
        return np.eye(q)
    _, s, vt = np.linalg.svd(M, full_matrices=True)
    tol = max(_ABS_TOL, rtol * (s[0] if s.size else 0.0))
    rank = int((s > tol).sum())
    return vt[rank:].T


class NullProjector:
    """:math:`N_A` of a set of tasks at one configuration; build with :func:`null_projector`.

    Attributes:
        n: robots; m: stacked rows of the row-type tasks.
    """

    def __init__(self, n, rows, bases, rtol, structured=None):
        self.n = n
        self.r, self.c, self.v, self.m = rows
        self.rtol = rtol
        self._basis = None
        self._rowbasis = None
        if structured is None:
            structured = n > _DENSE_MAX_ROBOTS
        if not bases and not structured:
            # a handful of robots: one small SVD of the (m, 2n) rows beats the structured path's
            # fixed cost (the result is the same projector)
            self._groups, self._G = [], None
            if self.m:
                J = np.zeros((self.m, 2 * n))
                np.add.at(J, (self.r, self.c), self.v)
                _, sv, vt = np.linalg.svd(J, full_matrices=False)
                tol = max(_ABS_TOL, rtol * (sv[0] if sv.size else 0.0))
                self._rowbasis = vt[sv > tol].T
            return
        if bases:
            B = bases[0]
            for Bt in bases[1:]:
                B = B @ _null_of(B - Bt @ (Bt.T @ B), rtol)
            if self.m:
                JB = np.zeros((self.m, B.shape[1]))
                np.add.at(JB, self.r, self.v[:, None] * B[self.c])
                B = B @ _null_of(JB, rtol)
            self._basis = B
            return
        self._prepare_rows()

    # ---------------------------------------------------------------- row structure
    def _prepare_rows(self):
        n, r, c, v, m = self.n, self.r, self.c, self.v, self.m
        robot = c // 2
        pair = np.unique(r * n + robot)
        n_rob = np.bincount(pair // n, minlength=m)  # robots touched per row
        local_row = n_rob <= _LOCAL_MAX_ROBOTS
        loc = local_row[r]
        self._groups = []  # (cols (C, 2s), projectors (C, 2s, 2s)) per cluster size s
        self._G = None
        lr, lc, lv, lrob = r[loc], c[loc], v[loc], robot[loc]
        if lr.size:
            first = np.full(m, -1)
            first[lr[::-1]] = lrob[::-1]
            linked = lrob != first[lr]
            if linked.any():
                g = sparse.coo_array((np.ones(linked.sum()), (lrob[linked], first[lr][linked])),
                                     shape=(n, n))
                n_comp, label = connected_components(g, directed=False)
            else:
                n_comp, label = n, np.arange(n)
            # clusters that carry rows, renumbered 0..K-1, and every robot's slot in its cluster
            used = np.zeros(n_comp, bool)
            used[label[lrob]] = True
            cid = np.cumsum(used) - 1
            rob_in = np.flatnonzero(used[label])  # robots of the used clusters, ascending
            rc = cid[label[rob_in]]
            order = np.lexsort((rob_in, rc))
            rob_in, rc = rob_in[order], rc[order]
            size = np.bincount(rc)
            start = np.concatenate([[0], np.cumsum(size)[:-1]])
            slot_of = np.zeros(n, int)
            slot_of[rob_in] = np.arange(rob_in.size) - start[rc]
            # rows: their cluster and rank inside it
            rows = np.unique(lr)
            row_c = cid[label[first[rows]]]
            ro = np.lexsort((rows, row_c))
            rows, row_c = rows[ro], row_c[ro]
            n_rows = np.bincount(row_c, minlength=size.size)
            rstart = np.concatenate([[0], np.cumsum(n_rows)[:-1]])
            row_rank = np.zeros(m, int)
            row_rank[rows] = np.arange(rows.size) - rstart[row_c]
            e_c = cid[label[lrob]]
            for s_ in np.unique(size):
                members = np.flatnonzero(size == s_)  # clusters of this size
                pos = np.full(size.size, -1)
                pos[members] = np.arange(members.size)
                k = max(2 * s_, int(n_rows[members].max()))
                blocks = np.zeros((members.size, k, 2 * s_))
                sel = pos[e_c] >= 0
                np.add.at(blocks, (pos[e_c[sel]], row_rank[lr[sel]],
                                   2 * slot_of[lrob[sel]] + lc[sel] % 2), lv[sel])
                # batched SVDs (not Gram eigenvalues, whose round-off hides s < sqrt(eps))
                _, sv, vt = np.linalg.svd(blocks)  # sv (C, 2s), vt (C, 2s, 2s)
                tol = np.maximum(_ABS_TOL, self.rtol * sv[:, :1])
                null_dir = (sv <= tol).astype(float)
                proj = np.einsum("kji,kj,kjl->kil", vt, null_dir, vt)
                robs = rob_in[(start[members][:, None] + np.arange(s_)[None, :])]  # (C, s)
                cols = np.stack([2 * robs, 2 * robs + 1], axis=2).reshape(members.size, 2 * s_)
                self._groups.append((cols, proj))
        if not local_row.all():
            gl = ~loc
            grows, gidx = np.unique(r[gl], return_inverse=True)
            G = np.zeros((grows.size, 2 * n))
            np.add.at(G, (gidx, c[gl]), v[gl])
            A = self._local(G.T)  # (2n, g): the global rows' part outside the local row space
            # rank of A relative to the size of G: rows already spanned by the local rows leave
            # only round-off in A, which must not count as a constraint
            u, sv, _ = np.linalg.svd(A, full_matrices=False)
            tol = max(_ABS_TOL, self.rtol * max(float(np.linalg.norm(G)), float(sv[0]) if sv.size else 0.0))
            self._G = u[:, sv > tol]  # orthonormal basis of range(A)

    def _local(self, x):
        """P_L x for x (2n, k)."""
        y = x.copy()
        for cols, proj in self._groups:
            y[cols] = np.einsum("kij,kjc->kic", proj, x[cols])
        return y

    # ---------------------------------------------------------------- public
    def project(self, v) -> np.ndarray:
        """:math:`N_A v` for velocities v (n, 2)."""
        x = np.asarray(v, dtype=np.float64).reshape(-1)
        if self._basis is not None:
            return (self._basis @ (self._basis.T @ x)).reshape(self.n, 2)
        if self._rowbasis is not None:
            R = self._rowbasis
            return (x - R @ (R.T @ x)).reshape(self.n, 2)
        y = self._local(x[:, None])[:, 0]
        if self._G is not None:
            U = self._G
            y = y - U @ (U.T @ y)
        return y.reshape(self.n, 2)

    def rows_times(self, v) -> np.ndarray:
        """:math:`J_A v` (m,) of the row-type tasks for velocities v (n, 2) (O(nnz))."""
        x = np.asarray(v, dtype=np.float64).reshape(-1)
        return np.bincount(self.r, weights=self.v * x[self.c], minlength=self.m)

    def violation(self, v) -> float:
        """How far v (n, 2) is from the protected null space: ``max |J_A v|`` over the rows, or
        ``|v - N_A v|_inf`` for basis-type tasks."""
        out = 0.0
        if self.m:
            out = float(np.abs(self.rows_times(v)).max())
        if self._basis is not None:
            out = max(out, float(np.abs(np.asarray(v).reshape(-1) - self.project(v).reshape(-1)).max()))
        return out


def null_projector(p, tasks, rtol: float = 1e-9, structured=None) -> NullProjector:
    """Prepare :math:`N_A` of ``tasks`` at positions ``p`` (n, 2) (see the module docstring;
    ``structured`` as in :func:`projector_from_parts`)."""
    p = as_positions(p)
    if not (isinstance(rtol, (int, float, np.floating)) and np.isfinite(rtol) and 0 < rtol < 1):
        raise InvalidInput(f"rtol: expected a float in (0, 1), got {rtol!r}")
    return projector_from_parts(p.shape[0], task_parts(p, tasks), rtol, structured)


def augmented_null_project(p, tasks, v, rtol: float = 1e-9) -> np.ndarray:
    r"""Project velocities onto the intersection of the tasks' null spaces: :math:`N_A v`.

    Args:
        p: (n, 2) positions, m.
        tasks: the task objects (e.g. the higher-priority levels of a mission's stack); a task with
            no active rows constrains nothing.
        v: (n, 2) velocities (any units: the projector is linear).
        rtol: relative singular-value tolerance of the rank decisions.

    Returns:
        (n, 2) array :math:`(I - J_A^\dagger J_A) v` with :math:`J_A` the augmented *exact*
        Jacobian (obstacle rows include the robot-robot cross terms), so that
        :math:`J_i N_A v = 0` for every task i. O(n) for the missions' tasks.
    """
    p = as_positions(p)
    v = as_velocities(v, p.shape[0])
    return null_projector(p, tasks, rtol).project(v)


# ================================================================================================
# batches
# ================================================================================================
# Protected tasks of B environments at once, p (B, n, 2) with alive (B, n) (lost robots keep their
# slot). Every task's exact Jacobian rows are sorted by structure, one fixed slot per robot:
#
# * local rows touch one robot (circle rows; obstacle rows of a point, a segment or the ball):
#   (B, n, 2) arrays, row i on robot i's columns, 0 where there is no row;
# * pair rows touch two robots (obstacle rows whose obstacle is robot j, with the exact cross
#   term -r_i on j's columns): (r (B, n, 2), partner j (B, n));
# * global rows touch every robot (barycenter, variance, axis variance, perimeter): (B, n, 2);
# * basis tasks (rigid formation: the common translations; move-to-goal: nothing).
#
# The projector is then built without a loop over the envs. The local rows of each robot give a
# 2 x 2 projector P_L in closed form (one row: I - r r^T / |r|^2; several: the SVD of the (k, 2)
# block from a two-column QR and the closed-form SVD of the 2 x 2 triangle, so rank decisions
# keep an SVD's accuracy). The pair and global rows, few per env, are the "coupled" rows C, and
# with A = P_L C^T (2n, c):
#
#     N_A = P_L - U U^T,   U an orthonormal basis of range(A)
#
# (exact: null(L) and null(C) intersect in the part of null(L) orthogonal to P_L range(C^T)).
# U is built in two blocks, as the single structured path treats its global rows: the global
# rows' part first, then the pair rows' part with the first block's range taken out. Each block
# uses the same closed form in the envs with at most two columns and one batched LAPACK SVD
# over the envs with more. Two shortcuts keep the missions' case small and exact: with no local
# rows the barycenter's rows span the mean translations T, orthogonal to every pair row (r - r
# = 0 on them), so U = [T, basis of the pair rows] without any solve for T; and the two rows of
# a mutual pair (robot i's for robot j, j's for i, at any obstacle level) are the same row, kept
# once. The pair block is (2n, c_p) per env, c_p = the distinct robot pairs with a row
# (compacted over the batch): for the missions' n <= ~10 this small dense solve is the one
# place a (2n, c) block is built, and nothing (2n)^2 is built while c_p < 2n. With a translation
# basis protected (rigid formation) the result is the mean velocity of the env's robots,
# projected in the plane by the null space of the 2-column matrix J_A T (closed form again).
# Above 16 robot slots (where the pair rows could make the block large), for tasks this module
# does not know the rows of, and for a single env (B = 1, where the batched path's fixed cost
# loses to one small dense SVD), each env goes through the single NullProjector instead: a loop
# over the envs, off the hot path of the batched missions.
#
# Rank decisions: singular values below rtol times the largest (or 1e-12); for the coupled rows
# the reference is the largest of the block's s_max, the raw coupled row norms and the local
# blocks' s_max, so that coupled rows spanned by earlier rows (round-off) do not count. The
# projector of env b equals the single projector of p[b][alive[b]] (any exact method gives the
# same N_A; they can differ only for singular values within a few orders of magnitude of the
# tolerance, where the rank decision itself is ambiguous).

_BATCH_DENSE_MAX_ROBOTS = _DENSE_MAX_ROBOTS  # above: per-env NullProjector (structured, O(n))


class BatchPart:
    """One task's exact Jacobian rows on a batch, by structure (see the comment above).

    Attributes:
        task: the task.
        active: (B,) bool, whether the task constrains anything in each env (it has a basis or
            at least one row, as the single path's m > 0).
        local, pair, glob: the row arrays (lists; computed on first use, so a task that no env
            protects costs only ``active``).
        basis: None, "translations" or "none" (a null space of {0}).
        translations: whether the global rows are the barycenter's (the mean translations).
        single: for a task of unknown rows, its single part per env (list of B), else None.
        pair_family: pair rows of one family on the same two robots are one row (the obstacle
            rows of i about j and of j about i, at any level: family 0); rows of different
            families on them are different rows (the escape's tangent rows: family 1).
    """

    __slots__ = ("task", "active", "basis", "translations", "single", "pair_family", "_make",
                 "_rows")

    def __init__(self, task, active, make=None, basis=None, translations=False, single=None,
                 pair_family=0):
        self.task, self.active = task, active
        self.basis, self.translations, self.single = basis, translations, single
        self.pair_family = int(pair_family)
        self._make, self._rows = make, None

    def _get(self, key):
        if self._rows is None:
            self._rows = self._make() if self._make is not None else {}
        return self._rows.get(key, [])

    @property
    def local(self) -> list:
        """Rows on one robot, (B, n, 2) each (row i on robot i's columns, 0: no row)."""
        return self._get("local")

    @property
    def pair(self) -> list:
        """Rows on two robots, (r (B, n, 2), partner (B, n)) each: r_i on i, -r_i on the partner."""
        return self._get("pair")

    @property
    def glob(self) -> list:
        """Rows over every robot, (B, n, 2) each (0 in dead slots)."""
        return self._get("glob")


def _unmodified(task, base) -> bool:
    """Whether ``task`` computes its rows as ``base`` does (no override of a row method)."""
    t = type(task)
    return t is base or (isinstance(task, base) and all(
        getattr(t, k) is getattr(base, k)
        for k in ("_coo", "_jacobian", "null_basis", "_prepare", "_prepare_b", "full_jacobian")
        if hasattr(base, k)))


def _xy(a) -> np.ndarray:
    """(B, n) complex x + iy or (B, n, 2) float as (B, n, 2) float64."""
    a = np.asarray(a)
    if np.iscomplexobj(a):
        return np.stack([a.real, a.imag], axis=-1)
    return a.astype(np.float64, copy=False)


def _centred(p, alive, count):
    """Deviations from each env's barycenter of its alive robots, (B, n, 2), 0 in dead slots."""
    am = alive[:, :, None]
    mean = np.where(am, p, 0.0).sum(axis=1) / np.maximum(count, 1)[:, None]
    return np.where(am, p - mean[:, None, :], 0.0)


def _point_b(point, B):
    """A task's (2,) point or per-env points (B, 2) as (B or 1, 1, 2)."""
    c = np.asarray(point, dtype=np.float64)
    if c.ndim == 2:
        if c.shape[0] != B:
            raise InvalidInput(f"{c.shape[0]} per-env points (B, 2) but the batch has B = {B} envs")
        return c[:, None, :]
    return c[None, None, :]


def _perimeter_rows(p, alive, count, target):
    """The perimeter row (B, n, 2) of each env.

    The polygon of its alive robots by angle around ``target``, as
    :class:`~nsb_gym.controllers.tasks.Perimeter` orders it.
    """
    B, n = alive.shape
    rel = p - _point_b(target, B)
    ang = np.where(alive, np.arctan2(rel[:, :, 1], rel[:, :, 0]), np.inf)
    order = np.argsort(ang, axis=1, kind="stable")[:, :, None]  # alive robots first, by angle
    q = np.take_along_axis(p, order, axis=1)
    j = np.arange(n)
    k = np.maximum(count, 1)[:, None]
    corner = (j < count[:, None])[:, :, None]
    side = np.where(corner, q - np.take_along_axis(q, ((j - 1) % k)[:, :, None], axis=1), 0.0)
    length = np.sqrt(side[..., 0] * side[..., 0] + side[..., 1] * side[..., 1])[..., None]
    u = np.divide(side, length, out=np.zeros_like(side), where=length > 0)
    row_sorted = np.where(corner, u - np.take_along_axis(u, ((j + 1) % k)[:, :, None], axis=1), 0.0)
    row = np.empty_like(row_sorted)
    np.put_along_axis(row, order, row_sorted, axis=1)
    return row


def _sides_pair(task, p, alive, state):
    """The rows of a :class:`~nsb_gym.controllers.tasks.Sides` as "pair" rows.

    Robot i's row is u_i on i and -u_i on the robot before it in angle order (its partner);
    from the prepared batch state if given, else prepared here.
    """
    s = state if state is not None and hasattr(state, "slot") else task._prepare_b(p, alive, {})
    u = np.where(s.corner, s.u, 0.0)
    r = np.zeros(alive.shape, dtype=np.complex128)
    np.put_along_axis(r, s.order, u, axis=1)
    partner = np.zeros(alive.shape, dtype=np.int64)
    np.put_along_axis(partner, s.order, np.where(
        s.corner, np.take_along_axis(s.order, s.prev, axis=1), 0), axis=1)
    return _xy(r), partner


def _obstacle_part(task, p, alive, state):
    """Rows of an :class:`~nsb_gym.controllers.ObstacleAvoidance` from its batched search.

    The prepared state's search, else a new one; r_i = (p_i - p_o) / |p_i - p_o| (0 on the
    obstacle), the exact row of :meth:`ObstacleAvoidance._coo` (``exact=True``).
    """
    c = getattr(state, "closest", None) if state is not None else None
    if c is None:
        c = task._search_b(p, alive, task.activation_range)
    dist = np.asarray(c.dist)
    rows = (dist < np.inf) & alive

    def make():
        d = np.where(rows, dist, 0.0)
        diff = p - _xy(c.point)
        r = np.divide(diff, d[..., None], out=np.zeros_like(diff), where=(d > 0)[..., None])
        robot = rows & (np.asarray(c.kind) == KIND_ROBOT)
        if not robot.any():
            return {"local": [r]}
        return {"local": [np.where(robot[..., None], 0.0, r)],
                "pair": [(np.where(robot[..., None], r, 0.0), np.where(robot, c.index, 0))]}

    return BatchPart(task, rows.any(axis=1), make)


def _escape_part(task, p, alive, state):
    """Rows of a :class:`~nsb_gym.controllers.TangentEscape` from its batch state (its speed per
    env or per vehicle: the single path cannot take a batch's speeds).

    The exact rows of :meth:`ObstacleAvoidance._coo` on the escape's state: J_i = t_i / rho_i
    (or t_i along a segment) on vehicle i, and -J_i on the other robot when that is its closest
    obstacle (a "pair" row).
    """
    s = state if isinstance(state, _ObstacleBatch) else task._prepare_b(p, alive, {})
    rows = s.rows & alive

    def make():
        j = np.where(rows[..., None], s.r, 0.0)
        robot = rows & (np.asarray(s.closest.kind) == KIND_ROBOT)
        if not robot.any():
            return {"local": [j]}
        return {"local": [np.where(robot[..., None], 0.0, j)],
                "pair": [(np.where(robot[..., None], j, 0.0), np.where(robot, s.closest.index, 0))]}

    return BatchPart(task, rows.any(axis=1), make, pair_family=1)


def _chain_part(task, p, alive, state):
    """Rows of a :class:`~nsb_gym.controllers.manet.ChainConnection` from its batch state.

    The exact rows (:meth:`ChainConnection.full_jacobian`, whatever ``owned``): the unit vector
    r_hat on the head's columns and -r_hat on the tail's when the tail is a robot (a "pair" row),
    alone when it is the base (a "local" row). Slots whose heads repeat in an env go to further
    row lists (one row per robot per list), so per-env link tables need no loop over the envs.
    """
    s = state if state is not None and hasattr(state, "tail_robot") else \
        task._prepare_b(p, alive, {})
    B, n = alive.shape
    rows = s.rows

    def make():
        m = s.m
        rank = np.zeros((B, m), dtype=np.int64)
        for a in range(1, m):
            rank[:, a] = ((s.head[:, :a] == s.head[:, a:a + 1]) & rows[:, :a]).sum(axis=1)
        u = np.stack([s.u.real, s.u.imag], axis=-1)
        out = {"local": [], "pair": []}
        for k in range(int(rank[rows].max(initial=-1)) + 1):
            sel = rows & (rank == k)
            loc, par = np.zeros((B, n, 2)), np.zeros((B, n, 2))
            partner = np.zeros((B, n), dtype=np.int64)
            bi, ai = np.nonzero(sel & ~s.tail_robot)
            loc[bi, s.head[bi, ai]] = u[bi, ai]
            bi, ai = np.nonzero(sel & s.tail_robot)
            par[bi, s.head[bi, ai]] = u[bi, ai]
            partner[bi, s.head[bi, ai]] = s.tail[bi, ai]
            out["local"].append(loc)
            out["pair"].append((par, partner))
        return out

    return BatchPart(task, rows.any(axis=1), make)


def batch_pin_part(alive, pinned) -> BatchPart:
    """Rows that hold the robots ``pinned`` (B, n) bool still: a unit row on each one's x and on
    its y column. Protected with the tasks' parts, they keep the projection's corrections of
    those robots at 0 (e.g. scripted slots that take no correction), so that ``J_A delta = 0``
    holds with them left out."""
    on = np.asarray(alive, dtype=bool) & np.asarray(pinned, dtype=bool)
    e = on.astype(np.float64)
    z = np.zeros_like(e)

    def make():
        return {"local": [np.stack([e, z], -1), np.stack([z, e], -1)]}

    return BatchPart(None, on.any(axis=1), make)


def batch_task_part(task, p, alive, state=None, count=None) -> BatchPart:
    """The :class:`BatchPart` of ``task`` at p (B, n, 2) with alive (B, n).

    ``state``: the task's prepared batch state at p, whose obstacle search is reused (None:
    searched here). The rows are those of :func:`task_part_of_state` per env: every task's
    exact Jacobian (the obstacle task's with the cross terms of robot-robot rows). ``count``:
    the robots of each env, ``alive.sum(axis=1)``, if the caller has it.
    """
    B = alive.shape[0]
    count = alive.sum(axis=1) if count is None else count
    nonempty = count > 0
    if _unmodified(task, ObstacleAvoidance):
        return _obstacle_part(task, p, alive, state)
    if _unmodified(task, ChainConnection):
        return _chain_part(task, p, alive, state)
    if _unmodified(task, TangentEscape):
        return _escape_part(task, p, alive, state)
    if _unmodified(task, Barycenter):
        def make():
            e = np.where(alive, 1.0 / np.maximum(count, 1)[:, None], 0.0)
            z = np.zeros_like(e)
            return {"glob": [np.stack([e, z], -1), np.stack([z, e], -1)]}
        return BatchPart(task, nonempty, make, translations=True)
    if _unmodified(task, Variance):
        def make():
            k = 2.0 / np.maximum(count, 1)
            return {"glob": [k[:, None, None] * _centred(p, alive, count)]}
        return BatchPart(task, nonempty, make)
    if _unmodified(task, AxisVariance):
        def make():
            d = (2.0 / np.maximum(count, 1))[:, None, None] * _centred(p, alive, count)
            z = np.zeros_like(d[..., 0])
            return {"glob": [np.stack([d[..., 0], z], -1), np.stack([z, d[..., 1]], -1)]}
        return BatchPart(task, nonempty, make)
    if _unmodified(task, Circle):
        def make():
            return {"local": [np.where(alive[..., None], p - _point_b(task.center, B), 0.0)]}
        return BatchPart(task, nonempty, make)
    if _unmodified(task, Perimeter):
        def make():
            return {"glob": [_perimeter_rows(p, alive, count, task.target)]}
        return BatchPart(task, nonempty, make)
    if _unmodified(task, Sides):
        def make():
            return {"pair": [_sides_pair(task, p, alive, state)]}
        return BatchPart(task, nonempty, make)
    if _unmodified(task, RigidFormation):
        return BatchPart(task, nonempty, basis="translations")
    if _unmodified(task, MoveToGoal):
        return BatchPart(task, nonempty, basis="none")
    # rows this module does not know: the single part of every env (a loop over the envs)
    single = [task_part_of_state(task, p[b][alive[b]]) if nonempty[b] else None for b in range(B)]
    active = np.array([s is not None and (s[0] == "basis" or s[1][3] > 0) for s in single])
    return BatchPart(task, active, single=single)


def batch_task_parts(p, alive, tasks, states=None) -> list:
    """:class:`BatchPart` of every task at p (B, n, 2) with alive (B, n) (None: all alive).

    ``states``: {id(task): prepared batch state} (e.g. ``Sim.expert_states[1]``).
    """
    p = as_batch_positions(p)
    alive = as_alive(alive, p.shape[:2])
    states = states or {}
    count = alive.sum(axis=1)
    return [batch_task_part(t, p, alive, states.get(id(t)), count) for t in tasks]


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _svd2(a, b):
    """Closed-form SVD of the two-column matrices [a b], a and b (..., L) (batched).

    A QR of the two columns (larger norm first, Gram-Schmidt with one reorthogonalization:
    R = [[f, g], [0, h]]) and the closed-form SVD of the 2 x 2 triangle (LAPACK's dlas2 for the
    singular values, s_min = f h / s_max without cancellation), so the singular values are as
    accurate as an SVD's. Returns (s_max, s_min, v1 (..., 2) the right singular vector of s_max
    in (a, b) coordinates, q1, q2 (..., L) an orthonormal basis of the column span (q2 = 0 when
    h = 0), u (..., 2) the left singular vector of s_max in (q1, q2) coordinates).
    """
    na, nb = np.sqrt(_dot(a, a)), np.sqrt(_dot(b, b))
    swap = nb > na
    sw = swap[..., None]
    x, y = np.where(sw, b, a), np.where(sw, a, b)
    f = np.maximum(na, nb)
    q1 = np.divide(x, f[..., None], out=np.zeros_like(x), where=f[..., None] > 0)
    g = _dot(q1, y)
    w = y - g[..., None] * q1
    t = _dot(q1, w)
    w -= t[..., None] * q1
    g = g + t
    h = np.sqrt(_dot(w, w))
    q2 = np.divide(w, h[..., None], out=np.zeros_like(w), where=h[..., None] > 0)
    s_max = 0.5 * (np.hypot(f + h, g) + np.hypot(f - h, g))
    s_min = np.divide(f * h, s_max, out=np.zeros_like(s_max), where=s_max > 0)
    # right singular vector of R for s_max: the top eigenvector of R^T R
    phi = 0.5 * np.arctan2(2.0 * f * g, f * f - g * g - h * h)
    c, s = np.cos(phi), np.sin(phi)
    v1 = np.where(sw, np.stack([s, c], -1), np.stack([c, s], -1))
    # left singular vector: R v / s_max in (q1, q2) coordinates
    inv = np.divide(1.0, s_max, out=np.zeros_like(s_max), where=s_max > 0)
    u = np.stack([(f * c + g * s) * inv, h * s * inv], -1)
    return s_max, s_min, v1, q1, q2, u


def _masked(x, sel):
    """``x`` with the envs outside ``sel`` (B, 1, 1) bool zeroed (None: all kept)."""
    return x if sel is None else np.where(sel, x, 0.0)


def _rank2(s_max, s_min, ref, rtol):
    tol = np.maximum(_ABS_TOL, rtol * np.maximum(ref, s_max))
    return (s_max > tol).astype(np.int64) + (s_min > tol)


def _null2(v1, rank):
    """Projector (..., 2, 2) onto the null space of a (k, 2) block of rank ``rank``.

    v1 is the block's top right singular vector: I (rank 0), v2 v2^T (rank 1), 0 (rank 2).
    """
    v2 = np.stack([-v1[..., 1], v1[..., 0]], -1)
    P = v2[..., :, None] * v2[..., None, :]
    P = np.where((rank == 1)[..., None, None], P, 0.0)
    return np.where((rank == 0)[..., None, None], np.eye(2), P)


class BatchNullProjector:
    """:math:`N_A` of the protected tasks of B envs (see the comment above the batches section).

    Build with :func:`batch_projector_from_parts` or :func:`batch_null_projector`.

    Attributes:
        B, n: envs and robot slots; alive (B, n); on (B,) bool, the envs with a protected task
        (the others pass velocities through, as no projector in the single path); per_env:
        whether the envs go through the single :class:`NullProjector` one by one.
    """

    def __init__(self, alive, parts, mask, rtol=1e-9, per_env=None):
        self.alive = alive
        self.B, self.n = B, n = alive.shape
        self.rtol = float(rtol)
        mask = np.asarray(mask, dtype=bool).reshape(B, len(parts))
        self.on = mask.any(axis=1)
        if per_env is None:
            # one env: the single projector's dense SVD beats the batched path's fixed cost
            per_env = B == 1 or n > _BATCH_DENSE_MAX_ROBOTS or \
                any(pt.single is not None for pt in parts)
        self.per_env = bool(per_env)
        if self.per_env:
            self._singles = [self._single_of(parts, mask, b) if self.on[b] else None
                             for b in range(B)]
            return
        self._build(parts, mask)

    # ---------------------------------------------------------------- per env (single path)
    def _single_of(self, parts, mask, b) -> NullProjector:
        """The single NullProjector of env b (its alive robots, compressed indexing)."""
        a = self.alive[b]
        slot = np.flatnonzero(a)
        na = slot.size
        pos = np.full(self.n, -1)
        pos[slot] = np.arange(na)
        out = []
        for pt, on in zip(parts, mask[b], strict=True):
            if not on:
                continue
            if pt.single is not None:
                out.append(pt.single[b])
            elif pt.basis == "translations":
                out.append(("basis", np.tile(np.eye(2), (na, 1)) / np.sqrt(na)))
            elif pt.basis == "none":
                out.append(("basis", np.zeros((2 * na, 0))))
            else:
                out.append(("rows", _env_entries(pt, b, slot, pos)))
        return projector_from_parts(na, out, self.rtol)

    # ---------------------------------------------------------------- vectorized
    def _build(self, parts, mask):
        B, rtol = self.B, self.rtol
        loc, pairs, glob, glob_of = [], [], [], []
        trans = np.zeros(B, dtype=bool)
        zero = np.zeros(B, dtype=bool)
        for pt, on in zip(parts, mask.T, strict=True):
            if not on.any():
                continue
            if pt.basis == "translations":
                trans |= on
                continue
            if pt.basis == "none":
                zero |= on
                continue
            sel = None if on.all() else on[:, None, None]
            loc += [_masked(r, sel) for r in pt.local]
            pairs += [(_masked(r, sel), j, pt.pair_family) for r, j in pt.pair]
            if pt.glob:
                glob += [_masked(g, sel) for g in pt.glob]
                glob_of.append((pt, on))
        # the global rows are the barycenter's alone: their range is the mean translations
        self._bary = glob_of[0][1] if len(glob_of) == 1 and glob_of[0][0].translations else None
        self._zero, self._trans = zero, trans & ~zero
        self._loc = np.stack(loc, axis=2) if loc else None  # (B, n, k, 2)
        self._glob = np.stack(glob, axis=-1) if glob else None  # (B, n, 2, g)
        ref = self._build_local(rtol)
        self._build_pairs(pairs)
        self._build_coupled(ref)
        self._build_translations(rtol)

    def _build_local(self, rtol):
        """P_L (B, n, 2, 2) of every robot's own rows (None: identity everywhere).

        Returns the largest local singular value of each env (B,).
        """
        self._P = None
        if self._loc is None:
            return np.zeros(self.B)
        L = self._loc
        if L.shape[2] == 1:  # one row r per robot: P = I - r r^T / |r|^2 (rank 1 iff r != 0)
            r = L[:, :, 0]
            s2 = r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1]
            s_max = np.sqrt(s2)
            on = s_max > _ABS_TOL  # s > max(1e-12, rtol s) with rtol < 1
            if on.any():
                inv = np.divide(1.0, s2, out=np.zeros_like(s2), where=on)
                self._P = np.eye(2) - r[..., :, None] * (r * inv[..., None])[..., None, :]
            return s_max.max(axis=1)
        s_max, s_min, v1, *_ = _svd2(L[..., 0], L[..., 1])
        rank = _rank2(s_max, s_min, 0.0, rtol)
        if rank.any():
            self._P = _null2(v1, rank)
        return s_max.max(axis=1)

    def _build_pairs(self, pairs):
        """The pair rows, one per robot pair and env, compacted (the rows that exist first).

        Robot ``_pi``, partner ``_pj`` (B, c_p), row ``_pr`` (B, c_p, 2), count ``_pn`` (B,).

        The row of robot i for obstacle robot j (r at i, -r at j, r = (p_i - p_j) / |p_i - p_j|)
        and the row of j for i (at any obstacle level) are the same row: one is kept, per
        family (:attr:`BatchPart.pair_family`).
        """
        self._pi = self._pj = self._pr = self._pn = None
        if not pairs:
            return
        n = self.n
        r = np.concatenate([x for x, _, _ in pairs], axis=1)  # (B, K n, 2)
        j = np.concatenate([y for _, y, _ in pairs], axis=1)
        i = np.broadcast_to(np.tile(np.arange(n), len(pairs)), j.shape)
        fam = np.repeat(np.array([f for _, _, f in pairs], dtype=np.int64), n)[None, :]
        valid = (r[..., 0] != 0) | (r[..., 1] != 0)
        if not valid.any():
            return
        end = (int(fam.max()) + 1) * n * n
        key = np.where(valid, fam * n * n + np.minimum(i, j) * n + np.maximum(i, j), end)
        order = np.argsort(key, axis=1, kind="stable")
        ks = np.take_along_axis(key, order, axis=1)
        keep = ks < end
        keep[:, 1:] &= ks[:, 1:] != ks[:, :-1]
        count = keep.sum(axis=1)
        cmax = int(count.max())
        sel = np.take_along_axis(order, np.argsort(~keep, axis=1, kind="stable")[:, :cmax], axis=1)
        self._pr = np.take_along_axis(r, sel[..., None], axis=1)
        self._pi = np.take_along_axis(i, sel, axis=1)
        self._pj = np.take_along_axis(j, sel, axis=1)
        self._pn = count

    def _local(self, x):
        """P_L x for x (B, n, 2) (envs and robots without local rows: x)."""
        if self._P is None:
            return x
        return np.einsum("bnij,bnj->bni", self._P, x)

    def _build_coupled(self, ref):
        """U (B, 2n, w), an orthonormal basis of range(P_L C^T), or None.

        Zero columns stand for the dropped directions.

        Two blocks, as the single structured path: the global rows' part P_L G^T, then the pair
        rows' part with the first block's range taken out (the barycenter's translations are
        orthogonal to every pair row, so with no local rows nothing is taken out), each with
        the closed form up to two columns per env and a batched SVD of the envs with more.
        """
        B, n = self.B, self.n
        self._U = None
        blocks = []
        if self._glob is not None:
            G = self._glob
            ref = np.maximum(ref, np.sqrt(np.einsum("bnig,bnig->bg", G, G)).max(axis=1))
        if self._pr is not None:
            r = self._pr
            ref = np.maximum(ref, np.sqrt(2.0 * np.einsum("bki,bki->bk", r, r)).max(axis=1))
        # with no local rows the barycenter's rows span the translations T, orthogonal to every
        # pair row (r - r = 0 on them): U = [T, basis of the pair rows]
        translations = self._bary is not None and self._P is None
        if translations:
            on = self._bary & self.alive.any(axis=1)
            cnt = np.maximum(np.count_nonzero(self.alive, axis=1), 1)
            t = np.where(self.alive & on[:, None], 1.0 / np.sqrt(cnt)[:, None], 0.0)
            T = np.zeros((B, n, 2, 2))
            T[:, :, 0, 0] = T[:, :, 1, 1] = t
            blocks.append(T.reshape(B, 2 * n, 2))
        elif self._glob is not None:
            G = self._glob
            A = G if self._P is None else np.einsum("bnij,bnjg->bnig", self._P, G)
            g = G.shape[-1]
            blocks.append(self._range(A.reshape(B, 2 * n, g), np.full(B, g), ref))
        if self._pr is not None:
            r, i, j = self._pr, self._pi, self._pj
            cp = r.shape[1]
            bi = np.arange(B)[:, None]
            k = np.arange(cp)[None, :]
            if self._P is None:
                ri = rj = r
            else:
                ri = np.einsum("bkij,bkj->bki", self._P[bi, i], r)
                rj = np.einsum("bkij,bkj->bki", self._P[bi, j], r)
            A = np.zeros((B, n, 2, cp))
            A[bi, i, :, k] = ri
            A[bi, j, :, k] = -rj
            A = A.reshape(B, 2 * n, cp)
            if blocks and not translations:
                Ug = blocks[0]
                for _ in range(2):  # Gram-Schmidt, twice
                    A = A - np.einsum("bkc,bcq->bkq", Ug, np.einsum("bkc,bkq->bcq", Ug, A))
            blocks.append(self._range(A, self._pn, ref))
        if blocks:
            self._U = blocks[0] if len(blocks) == 1 else np.concatenate(blocks, axis=2)

    def _range(self, A, ncol, ref):
        """Orthonormal basis (B, N, w) of range(A) for A (B, N, c).

        Env b's ``ncol[b]`` columns come first (the others are 0); singular values below
        rtol * max(ref, s_max) (or 1e-12) are dropped (zero columns).
        """
        B, N, c = A.shape
        rtol = self.rtol
        small = ncol <= 2
        w = c if c <= 2 else (2 if small.all() else max(2, min(N, c)))
        U = np.zeros((B, N, w))
        if small.any():
            sub = slice(None) if small.all() else small
            As = A[sub]
            if c == 1:
                a = As[..., 0]
                s = np.sqrt(_dot(a, a))
                tol = np.maximum(_ABS_TOL, rtol * np.maximum(ref[sub], s))
                U[sub, :, 0] = np.divide(a, s[:, None], out=np.zeros_like(a),
                                         where=(s > tol)[:, None])
            else:
                s_max, s_min, _, q1, q2, u = _svd2(As[..., 0], As[..., 1])
                rank = _rank2(s_max, s_min, ref[sub], rtol)
                first = np.where((rank == 1)[:, None], u[:, :1] * q1 + u[:, 1:] * q2, q1)
                U[sub, :, 0] = np.where((rank >= 1)[:, None], first, 0.0)
                U[sub, :, 1] = np.where((rank == 2)[:, None], q2, 0.0)
        if not small.all():
            big = ~small
            u, s, _ = np.linalg.svd(A[big], full_matrices=False)
            tol = np.maximum(_ABS_TOL, rtol * np.maximum(ref[big], s[:, 0]))
            # LAPACK leaves round-off in the rows of dead robots (zero rows of A): drop it, so
            # their entries pass through exactly
            live = np.repeat(self.alive[big], 2, axis=1)[:, :, None]
            U[big, :, :u.shape[-1]] = np.where(live, u, 0.0) * (s > tol[:, None])[:, None, :]
        return U

    def _build_translations(self, rtol):
        """For envs with the translations protected: the planar null projector N (B, 2, 2).

        N projects onto the null space of the rows restricted to the translations, J_A T (each
        row's sum over the robots, / sqrt(count)).
        """
        self._N = None
        if not self._trans.any():
            return
        cols = []
        if self._loc is not None:
            cols.append(self._loc.reshape(self.B, -1, 2))  # row of robot i: r_i / sqrt(count)
        if self._glob is not None:
            cols.append(self._glob.sum(axis=1).transpose(0, 2, 1))
        # pair rows: r_i - r_i = 0 on the translations
        if not cols:
            self._N = np.broadcast_to(np.eye(2), (self.B, 2, 2))
            return
        cnt = np.maximum(np.count_nonzero(self.alive, axis=1), 1)
        M = np.concatenate(cols, axis=1) / np.sqrt(cnt)[:, None, None]  # (B, L, 2)
        s_max, s_min, v1, *_ = _svd2(M[..., 0], M[..., 1])
        self._N = _null2(v1, _rank2(s_max, s_min, 0.0, rtol))

    # ---------------------------------------------------------------- public
    def project(self, v) -> np.ndarray:
        """:math:`N_A v` per env for velocities v (B, n, 2).

        Dead robots' entries and envs without a protected task pass through.
        """
        x = np.asarray(v, dtype=np.float64).reshape(self.B, self.n, 2)
        if self.per_env:
            out = x.copy()
            for b, proj in enumerate(self._singles):
                if proj is not None:
                    a = self.alive[b]
                    out[b, a] = proj.project(x[b, a])
            return out
        y = self._local(x)
        if self._U is not None:
            U = self._U
            yf = y.reshape(self.B, -1)
            yf = yf - np.einsum("bkc,bc->bk", U, np.einsum("bkc,bk->bc", U, yf))
            y = yf.reshape(self.B, self.n, 2)
        am = self.alive[:, :, None]
        if self._trans.any():
            cnt = np.maximum(np.count_nonzero(self.alive, axis=1), 1)[:, None]
            mean = np.where(am, x, 0.0).sum(axis=1) / cnt
            t = np.einsum("bij,bj->bi", self._N, mean)
            y = np.where(self._trans[:, None, None], np.where(am, t[:, None, :], x), y)
        if self._zero.any():
            y = np.where(self._zero[:, None, None], np.where(am, 0.0, x), y)
        if not self.on.all():
            y = np.where(self.on[:, None, None], y, x)
        return y if y is not x else x.copy()

    def rows_times(self, v) -> np.ndarray:
        """|J_A v| of the protected rows, the largest per env (B,) (0 without rows)."""
        x = np.asarray(v, dtype=np.float64).reshape(self.B, self.n, 2)
        out = np.zeros(self.B)
        if self.per_env:
            for b, proj in enumerate(self._singles):
                if proj is not None and proj.m:
                    out[b] = np.abs(proj.rows_times(x[b, self.alive[b]])).max()
            return out
        if self._loc is not None:
            out = np.maximum(out, np.abs(np.einsum("bnkj,bnj->bnk", self._loc, x)).max(axis=(1, 2)))
        if self._glob is not None:
            out = np.maximum(out, np.abs(np.einsum("bnjg,bnj->bg", self._glob, x)).max(axis=1))
        if self._pr is not None:
            bi = np.arange(self.B)[:, None]
            d = x[bi, self._pi] - x[bi, self._pj]
            out = np.maximum(out, np.abs(np.einsum("bki,bki->bk", self._pr, d)).max(axis=1))
        return out

    def violation(self, v) -> np.ndarray:
        """Per env (B,), how far v (B, n, 2) is from the protected null space.

        ``max |J_A v|`` over the rows, or ``|v - N_A v|_inf`` for basis-type tasks: the single
        :meth:`NullProjector.violation` of each env's alive robots (0 without a projector).
        """
        x = np.asarray(v, dtype=np.float64).reshape(self.B, self.n, 2)
        if self.per_env:
            out = np.zeros(self.B)
            for b, proj in enumerate(self._singles):
                if proj is not None:
                    out[b] = proj.violation(x[b, self.alive[b]])
            return out
        out = self.rows_times(x)
        basis = self._trans | self._zero
        if basis.any():
            diff = np.abs(x - self.project(x)).max(axis=(1, 2))
            out = np.where(basis, np.maximum(out, diff), out)
        return np.where(self.on, out, 0.0)


def _env_entries(pt, b, slot, pos):
    """Env b's rows of a :class:`BatchPart` as single-path entries (rows, cols, values, m).

    In the compressed indexing ``pos`` of its alive robots ``slot``.
    """
    rs, cs, vs = [], [], []
    m = 0
    for r in pt.local:
        rb = r[b, slot]
        k = slot.size
        rs.append(np.repeat(m + np.arange(k), 2))
        cs.append(np.stack([2 * np.arange(k), 2 * np.arange(k) + 1], 1).reshape(-1))
        vs.append(rb.reshape(-1))
        m += k
    for r, j in pt.pair:
        rb = r[b, slot]
        jb = pos[j[b, slot]]
        has = (rb[:, 0] != 0) | (rb[:, 1] != 0)
        i_, j_, rb = np.flatnonzero(has), jb[has], rb[has]
        rows = m + np.arange(i_.size)
        rs += [np.repeat(rows, 2), np.repeat(rows, 2)]
        cs += [np.stack([2 * i_, 2 * i_ + 1], 1).reshape(-1),
               np.stack([2 * j_, 2 * j_ + 1], 1).reshape(-1)]
        vs += [rb.reshape(-1), -rb.reshape(-1)]
        m += i_.size
    for g in pt.glob:
        gb = g[b, slot].reshape(-1)
        rs.append(np.full(gb.size, m))
        cs.append(np.arange(gb.size))
        vs.append(gb)
        m += 1
    if not rs:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0), 0
    r, c, v = np.concatenate(rs), np.concatenate(cs), np.concatenate(vs)
    keep = v != 0
    return r[keep], c[keep], v[keep], m


def batch_projector_from_parts(alive, parts, mask=None, rtol: float = 1e-9,
                               per_env=None) -> BatchNullProjector:
    """:class:`BatchNullProjector` of the :class:`BatchPart` ``parts``.

    ``mask`` (B, k) bool: which task protects in which env (None: every active task of every
    env). ``per_env``: None picks the vectorized path for B > 1 envs of up to 16 robot slots
    and the single NullProjector env by env otherwise (or for tasks of unknown rows); True or
    False forces one (both give the same projector).
    """
    alive = np.asarray(alive, dtype=bool)
    if mask is None:
        mask = np.stack([pt.active for pt in parts], axis=1) if parts else \
            np.zeros((alive.shape[0], 0), dtype=bool)
    return BatchNullProjector(alive, parts, mask, rtol, per_env)


def batch_null_projector(p, alive, tasks, rtol: float = 1e-9, states=None,
                         per_env=None) -> BatchNullProjector:
    """Prepare :math:`N_A` of ``tasks`` in every env of p (B, n, 2) with alive (B, n).

    Env b's projector is :func:`null_projector` of ``p[b][alive[b]]`` (every task that is
    active in env b). ``states``: {id(task): prepared batch state} to reuse (obstacle searches).
    """
    if not (isinstance(rtol, (int, float, np.floating)) and np.isfinite(rtol) and 0 < rtol < 1):
        raise InvalidInput(f"rtol: expected a float in (0, 1), got {rtol!r}")
    p = as_batch_positions(p)
    alive = as_alive(alive, p.shape[:2])
    return batch_projector_from_parts(alive, batch_task_parts(p, alive, tasks, states), None, rtol,
                                      per_env)
