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

from ._validate import as_positions, as_velocities
from .errors import InvalidInput

__all__ = ["augmented_jacobian", "augmented_null_project", "null_projector", "NullProjector",
           "task_parts", "task_part_of_state", "projector_from_parts"]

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
