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

Rank decisions use singular values below ``rtol`` times the largest (or an absolute 1e-12).
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from ._validate import as_positions, as_velocities
from .errors import InvalidInput

__all__ = ["augmented_jacobian", "augmented_null_project"]

_LOCAL_MAX_ROBOTS = 2  # rows touching more robots than this are handled as global rows
_ABS_TOL = 1e-12


def augmented_jacobian(p, tasks, exact: bool = True):
    """Sparse augmented Jacobian ``[J_1; ...; J_k]`` (CSR, (sum m_i, 2n)) of the tasks that have no
    null basis; the exact derivatives by default (see :meth:`Task.sparse_jacobian`)."""
    p = as_positions(p)
    mats = [t.sparse_jacobian(p, exact=exact) for t in tasks]
    if not mats:
        return sparse.csr_array((0, p.size))
    return sparse.vstack(mats, format="csr")


def _null_of(M: np.ndarray, rtol: float) -> np.ndarray:
    """Orthonormal basis of the null space of a small dense M (r, q): (q, q')."""
    q = M.shape[1]
    if M.shape[0] == 0 or q == 0:
        return np.eye(q)
    _, s, vt = np.linalg.svd(M, full_matrices=True)
    tol = max(_ABS_TOL, rtol * (s[0] if s.size else 0.0))
    rank = int((s > tol).sum())
    return vt[rank:].T


def _local_projector(J: sparse.csr_array, n: int, rtol: float):
    """Return a function x (2n, c) -> P_L x for the local rows J (each touching <= 2 robots)."""
    if J.shape[0] == 0:
        return lambda x: x.copy()
    coo = J.tocoo()
    keep = coo.data != 0
    r, col, val = coo.row[keep], coo.col[keep], coo.data[keep]
    robot = col // 2
    # robots linked by a row form a cluster
    first = np.full(J.shape[0], -1)
    first[r[::-1]] = robot[::-1]
    links = sparse.coo_array((np.ones(r.size), (robot, first[r])), shape=(n, n))
    n_comp, label = connected_components(links, directed=False)
    size = np.bincount(label, minlength=n_comp)
    cluster = label[robot]  # cluster of every entry
    single = size[cluster] == 1

    # single-robot clusters: 2x2 Gram per robot, projector onto its null space
    proj1, robots1 = None, None
    if single.any():
        b = np.zeros((J.shape[0], 2))
        np.add.at(b, (r[single], col[single] % 2), val[single])
        rows1 = np.unique(r[single])
        rob_of_row = first[rows1]
        robots1, inv = np.unique(rob_of_row, return_inverse=True)
        blocks = b[rows1]
        grams = np.zeros((robots1.size, 2, 2))
        np.add.at(grams, inv, blocks[:, :, None] * blocks[:, None, :])
        w, u = np.linalg.eigh(grams)  # ascending eigenvalues
        null_dir = (w <= np.maximum(_ABS_TOL, rtol * w[:, 1:2])).astype(float)
        proj1 = np.einsum("kij,kj,klj->kil", u, null_dir, u)

    # multi-robot clusters (mutual robot-robot rows): a small dense null basis each
    clusters = []
    multi = ~single
    if multi.any():
        order = np.argsort(cluster[multi], kind="stable")
        mr, mc, mv, ml = r[multi][order], col[multi][order], val[multi][order], cluster[multi][order]
        cuts = np.flatnonzero(np.diff(ml)) + 1
        for er, ec, ev in zip(np.split(mr, cuts), np.split(mc, cuts), np.split(mv, cuts)):
            rows_u, ri = np.unique(er, return_inverse=True)
            cols_u, ci = np.unique(np.concatenate([2 * (ec // 2), 2 * (ec // 2) + 1]),
                                   return_inverse=True)
            block = np.zeros((rows_u.size, cols_u.size))
            np.add.at(block, (ri, ci[:ec.size] + (ec % 2)), ev)
            clusters.append((cols_u, _null_of(block, rtol)))

    def apply(x):
        y = x.copy()
        if robots1 is not None:
            y3 = y.reshape(n, 2, -1)
            y3[robots1] = np.einsum("kij,kjc->kic", proj1, x.reshape(n, 2, -1)[robots1])
        for cols, B in clusters:
            y[cols] = B @ (B.T @ x[cols])
        return y

    return apply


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
    n = p.shape[0]
    v = as_velocities(v, n)
    if not (np.isfinite(rtol) and 0 < rtol < 1):
        raise InvalidInput(f"rtol: expected a float in (0, 1), got {rtol}")
    tasks = list(tasks)
    bases = [b for b in (t.null_basis(p) for t in tasks) if b is not None]
    row_tasks = [t for t in tasks if t.null_basis(p) is None]
    J = augmented_jacobian(p, row_tasks)
    x = v.reshape(-1)
    if bases:
        # intersect the small bases, then impose the row constraints inside the basis
        B = bases[0]
        for Bt in bases[1:]:
            B = B @ _null_of(B - Bt @ (Bt.T @ B), rtol)
        if J.shape[0]:
            B = B @ _null_of(np.asarray(J @ B), rtol)
        return (B @ (B.T @ x)).reshape(n, 2)
    if J.shape[0] == 0:
        return v.copy()
    touch = np.diff(J.indptr)  # nonzeros per row = 2 x robots touched (at most)
    local = touch <= 2 * _LOCAL_MAX_ROBOTS
    PL = _local_projector(J[np.flatnonzero(local)], n, rtol)
    y = PL(x[:, None])[:, 0]
    if local.all():
        return y.reshape(n, 2)
    G = J[np.flatnonzero(~local)].toarray()  # (g, 2n), g small
    A = PL(G.T)  # (2n, g)
    c, *_ = np.linalg.lstsq(A, y, rcond=rtol)
    return (y - A @ c).reshape(n, 2)
