"""Shared helpers of the NSB core tests: finite differences, dense references, configurations.

The helpers are plain functions (imported by the test modules as ``from conftest import ...``);
all randomness goes through ``np.random.default_rng(seed)`` with the seed drawn by hypothesis.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, settings

#: hypothesis settings of the property tests (modest budget, no deadline)
PROPS = settings(max_examples=50, deadline=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
FEW = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def fd_jacobian(f, p, h=1e-6):
    """Central finite-difference Jacobian of ``f`` ((n, 2) -> (m,)) at ``p``, columns x1, y1, ..."""
    p = np.asarray(p, dtype=np.float64)
    n = p.shape[0]
    f0 = np.asarray(f(p))
    J = np.zeros((f0.size, 2 * n))
    for k in range(2 * n):
        dp = np.zeros(2 * n)
        dp[k] = h
        dp = dp.reshape(n, 2)
        fp, fm = np.asarray(f(p + dp)), np.asarray(f(p - dp))
        assert fp.shape == f0.shape == fm.shape, "perturbation changed the task dimension"
        J[:, k] = (fp - fm) / (2 * h)
    return J


def dense_pinv(J):
    """Exact Moore-Penrose pseudo-inverse (numpy's SVD one)."""
    return np.linalg.pinv(J, rcond=1e-10)


def dense_null(J):
    """Dense null-space projector I - J^+ J."""
    return np.eye(J.shape[1]) - np.linalg.pinv(J, rcond=1e-10) @ J


def spd(rng, m, lo=0.5):
    """Random symmetric positive-definite (m, m) matrix, eigenvalues >= lo, exactly symmetric."""
    A = rng.normal(size=(m, m))
    G = A @ A.T / max(m, 1) + lo * np.eye(m)
    return 0.5 * (G + G.T)


def apply_gain(gain, e):
    return gain @ e if np.ndim(gain) == 2 else gain * e


def min_nonzero_sv(J, tol=1e-9):
    if J.size == 0:
        return np.inf
    s = np.linalg.svd(J, compute_uv=False)
    s = s[s > tol]
    return s.min() if s.size else np.inf


def polygon_positions(rng, n, scale, target=(0.0, 0.0)):
    """n robots at well-separated angles around ``target`` (random gaps, radii and labels).

    Consecutive angles differ by at least 0.3 * 2 pi / n and every robot is at least 0.3 * scale
    from the target, so the angle order is stable under finite-difference perturbations.
    """
    gaps = rng.uniform(0.3, 1.0, n)
    gaps *= 2 * np.pi / gaps.sum()
    ang = rng.uniform(-np.pi, np.pi) + np.cumsum(gaps)
    rad = scale * rng.uniform(0.3, 1.0, n)
    p = np.asarray(target) + np.c_[rad * np.cos(ang), rad * np.sin(ang)]
    return p[rng.permutation(n)]


def feature_distances(p, points, segments, avoid_robots):
    """Brute-force distance of every vehicle to every obstacle feature.

    Returns ``(D, T)``: D (n, K) distances to points, then segments, then robots (self = inf);
    T (n, n_segments) the unclipped projection parameter on every segment.
    """
    p = np.asarray(p, float)
    n = p.shape[0]
    cols, T = [], np.zeros((n, 0))
    for q in np.asarray(points, float).reshape(-1, 2):
        cols.append(np.linalg.norm(p - q, axis=1))
    segs = np.asarray(segments, float).reshape(-1, 2, 2)
    ts = []
    for a, b in segs:
        ab = b - a
        t = (p - a) @ ab / (ab @ ab)
        ts.append(t)
        q = a + np.clip(t, 0, 1)[:, None] * ab
        cols.append(np.linalg.norm(p - q, axis=1))
    if ts:
        T = np.stack(ts, axis=1)
    if avoid_robots:
        R = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
        np.fill_diagonal(R, np.inf)
        cols.extend(R.T)
    D = np.stack(cols, axis=1) if cols else np.full((n, 0), np.inf)
    return D, T


def nsb_reference(p, entries):
    """Dense NSB (3.7)-(3.8) from jacobian() and np.linalg.pinv.

    ``entries`` is a list of (task, sigma_d_vector, sigma_d_dot_vector_or_None, gain); returns
    (v (n, 2), list of own velocities, list of projectors).
    """
    n = p.shape[0]
    vs, Ns = [], []
    for task, sd, sdd, gain in entries:
        J = task.jacobian(p)
        x = apply_gain(gain, sd - task.value(p))
        if sdd is not None:
            x = x + sdd
        vs.append(np.linalg.pinv(J, rcond=1e-10) @ x if J.size else np.zeros(2 * n))
        Ns.append(dense_null(J) if J.size else np.eye(2 * n))
    v = np.zeros(2 * n)
    for vi, Ni in zip(reversed(vs), reversed(Ns), strict=True):
        v = vi + Ni @ v
    return v.reshape(n, 2), vs, Ns
