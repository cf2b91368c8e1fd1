r"""Projection onto the intersection of several tasks' null spaces (the augmented-Jacobian projector).

For tasks 1..k with Jacobians :math:`J_1, \dots, J_k`, the augmented Jacobian is
:math:`J_A = [J_1; \dots; J_k]` and its projector :math:`N_A = I - J_A^\dagger J_A` maps a velocity
onto :math:`N(J_1) \cap \dots \cap N(J_k)` (thesis 3.2, the augmented form of the priority
composition). A velocity correction projected by :math:`N_A` changes none of the k task velocities:
:math:`J_i N_A \delta = 0` for every i. This is *not* the nested product :math:`N_1 N_2 \cdots`,
which is not a projector when the null spaces are not orthogonal.

Nothing of size (2n)^2 is built. The rows are split by structure:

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

__all__ = ["augmented_jacobian", "augmented_null_project", "null_projector", "NullProjector"]

_LOCAL_MAX_ROBOTS = 2  # rows touching more robots than this are handled as global rows
_ABS_TOL = 1e-12


def _entries(p, tasks, exact=True):
    """Stacked nonzero entries (rows, cols, values, m) of the tasks' Jacobians."""
    rs, cs, vs, m = [], [], [], 0
    for t in tasks:
        r, c, v, mt = t.jacobian_entries(p, exact=exact)
        rs.append(np.asarray(r) + m)
        cs.append(np.asarray(c))
        vs.append(np.asarray(v, dtype=np.float64))
        m += int(mt)
    if not rs:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0), 0
    r, c, v = np.concatenate(rs), np.concatenate(cs), np.concatenate(vs)
    keep = v != 0
    return r[keep], c[keep], v[keep], m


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

    def __init__(self, n, rows, bases, rtol):
        self.n = n
        self.r, self.c, self.v, self.m = rows
        self.rtol = rtol
        self._basis = None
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
        self._single = self._clusters = None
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
            size = np.bincount(label, minlength=n_comp)
            cl = label[lrob]
            single = size[cl] == 1
            if single.any():
                b = np.zeros((m, 2))
                np.add.at(b, (lr[single], lc[single] % 2), lv[single])
                rows1 = np.unique(lr[single])
                robots1, inv = np.unique(first[rows1], return_inverse=True)
                # pad each robot's rows into a (k, 2) block and take batched SVDs (not the Gram's
                # eigenvalues, whose round-off would hide singular values below sqrt(eps))
                order = np.argsort(inv, kind="stable")
                slot = np.arange(order.size) - np.searchsorted(inv[order], inv[order])
                k = max(2, int(slot.max()) + 1)
                blocks = np.zeros((robots1.size, k, 2))
                blocks[inv[order], slot] = b[rows1[order]]
                _, sv, vt = np.linalg.svd(blocks)  # sv (r, 2), vt (r, 2, 2)
                tol = np.maximum(_ABS_TOL, self.rtol * sv[:, :1])
                null_dir = (sv <= tol).astype(float)
                proj1 = np.einsum("kji,kj,kjl->kil", vt, null_dir, vt)
                self._single = (robots1, proj1)
            if (~single).any():
                self._clusters = []
                mr, mc, mv, ml = lr[~single], lc[~single], lv[~single], cl[~single]
                order = np.argsort(ml, kind="stable")
                mr, mc, mv, ml = mr[order], mc[order], mv[order], ml[order]
                cuts = np.flatnonzero(np.diff(ml)) + 1
                for er, ec, ev in zip(np.split(mr, cuts), np.split(mc, cuts), np.split(mv, cuts)):
                    _, ri = np.unique(er, return_inverse=True)
                    rob = np.unique(ec // 2)
                    cols = np.stack([2 * rob, 2 * rob + 1], axis=1).reshape(-1)
                    block = np.zeros((ri.max() + 1, cols.size))
                    np.add.at(block, (ri, np.searchsorted(cols, ec)), ev)
                    self._clusters.append((cols, _null_of(block, self.rtol)))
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
        if self._single is not None:
            robots1, proj1 = self._single
            n = self.n
            y.reshape(n, 2, -1)[robots1] = np.einsum("kij,kjc->kic", proj1,
                                                     x.reshape(n, 2, -1)[robots1])
        if self._clusters:
            for cols, B in self._clusters:
                y[cols] = B @ (B.T @ x[cols])
        return y

    # ---------------------------------------------------------------- public
    def project(self, v) -> np.ndarray:
        """:math:`N_A v` for velocities v (n, 2)."""
        x = np.asarray(v, dtype=np.float64).reshape(-1)
        if self._basis is not None:
            return (self._basis @ (self._basis.T @ x)).reshape(self.n, 2)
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


def null_projector(p, tasks, rtol: float = 1e-9) -> NullProjector:
    """Prepare :math:`N_A` of ``tasks`` at positions ``p`` (n, 2) (see the module docstring)."""
    p = as_positions(p)
    if not (isinstance(rtol, (int, float, np.floating)) and np.isfinite(rtol) and 0 < rtol < 1):
        raise InvalidInput(f"rtol: expected a float in (0, 1), got {rtol!r}")
    tasks = list(tasks)
    bases, row_tasks = [], []
    for t in tasks:
        b = t.null_basis(p)
        (row_tasks if b is None else bases).append(t if b is None else b)
    return NullProjector(p.shape[0], _entries(p, row_tasks), bases, float(rtol))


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
