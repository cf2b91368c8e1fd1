"""Input validation shared by the NSB core (internal)."""

from __future__ import annotations

import math

import numpy as np

from .errors import InvalidGain, InvalidInput

__all__ = ["as_positions", "as_velocities", "as_vector", "check_gain", "as_points", "as_segments",
           "as_batch_positions", "as_alive", "as_batch_vector", "as_batch_velocities",
           "single_only"]


def _all_finite(a: np.ndarray) -> bool:
    """Whether every element of the float64 array ``a`` is finite (cheap: a finite sum proves it;
    only an overflowing sum of finite values needs the element-wise test)."""
    if a.size <= 8:
        return all(map(math.isfinite, a.ravel().tolist()))
    return math.isfinite(np.add.reduce(a, axis=None)) or bool(np.isfinite(a).all())


def as_positions(p, name: str = "p") -> np.ndarray:
    """Return ``p`` as a finite float64 (n, 2) array, n >= 1, or raise :class:`InvalidInput`."""
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 1:
        raise InvalidInput(f"{name}: expected an (n, 2) array of planar positions in m, got shape {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf; positions must be finite")
    return a


def as_velocities(v, n: int, name: str = "v") -> np.ndarray:
    """Return ``v`` as a finite float64 (n, 2) array, or raise :class:`InvalidInput`."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (n, 2):
        if a.shape == (2 * n,):
            a = a.reshape(n, 2)
        else:
            raise InvalidInput(f"{name}: expected shape ({n}, 2) (or ({2 * n},)), got {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a


def as_vector(x, m: int, name: str, allow_scalar: bool = False) -> np.ndarray:
    """Return ``x`` as a finite float64 (m,) vector; an (m/2, 2) array is flattened."""
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (m,):
        if allow_scalar and a.ndim == 0:
            a = np.full(m, float(a))
        elif a.ndim == 2 and a.size == m and a.shape[1] == 2:
            a = a.reshape(m)
        else:
            hint = " or a scalar" if allow_scalar else ""
            raise InvalidInput(f"{name}: expected shape ({m},){hint}, got {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a


def check_gain(gain):
    """Validate a task gain: a positive finite scalar, or a square positive-definite matrix.

    Returns a Python float for a scalar (never expanded into a matrix) or a float64 array.
    """
    g = np.asarray(gain, dtype=np.float64)
    if g.ndim == 0:
        if not np.isfinite(g) or g <= 0:
            raise InvalidGain(f"gain: a scalar gain must be finite and > 0, got {float(g)}")
        return float(g)
    if g.ndim != 2 or g.shape[0] != g.shape[1]:
        raise InvalidGain(f"gain: expected a scalar or a square (m, m) matrix, got shape {g.shape}")
    if not np.isfinite(g).all():
        raise InvalidGain("gain: matrix contains NaN or inf")
    sym = 0.5 * (g + g.T)
    if not np.allclose(g, g.T, atol=1e-12 * max(1.0, np.abs(g).max())):
        raise InvalidGain("gain: a matrix gain must be symmetric positive definite")
    if np.linalg.eigvalsh(sym).min() <= 0:
        raise InvalidGain("gain: matrix is not positive definite (an eigenvalue is <= 0)")
    return g.copy()


def as_points(points, name: str = "points") -> np.ndarray:
    """Return point obstacles as a finite (k, 2) array (k may be 0)."""
    if points is None:
        return np.zeros((0, 2))
    a = np.asarray(points, dtype=np.float64)
    if a.ndim == 1 and a.shape == (2,):
        a = a[None, :]
    if a.size == 0:
        return np.zeros((0, 2))
    if a.ndim != 2 or a.shape[1] != 2:
        raise InvalidInput(f"{name}: expected a (k, 2) array of points in m, got shape {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a.copy()


def as_segments(segments, name: str = "segments") -> np.ndarray:
    """Return segment obstacles as a finite (k, 2, 2) array of end points (k may be 0)."""
    if segments is None:
        return np.zeros((0, 2, 2))
    a = np.asarray(segments, dtype=np.float64)
    if a.size == 0:
        return np.zeros((0, 2, 2))
    if a.shape == (2, 2):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (2, 2):
        raise InvalidInput(f"{name}: expected a (k, 2, 2) array [[a, b], ...] in m, got {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a.copy()


# ------------------------------------------------------------------------- batched inputs
def as_batch_positions(p, name: str = "p") -> np.ndarray:
    """Return ``p`` as a finite float64 (B, n, 2) array (B >= 1, n >= 1), or raise
    :class:`InvalidInput`. Dead slots must hold finite values too (their value is ignored)."""
    a = np.asarray(p, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise InvalidInput(f"{name}: expected a (B, n, 2) batch of planar positions in m, "
                           f"got shape {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf; positions must be finite")
    return a


def as_alive(alive, shape, name: str = "alive") -> np.ndarray:
    """Return the (B, n) bool mask of robots in the arena (None: all), or raise
    :class:`InvalidInput`."""
    if alive is None:
        return np.ones(shape, dtype=bool)
    a = np.asarray(alive)
    if a.shape != tuple(shape) or a.dtype != bool:
        raise InvalidInput(f"{name}: expected a bool array of shape {tuple(shape)}, got "
                           f"{a.dtype} {a.shape}")
    return a


def as_batch_vector(x, B: int, m: int, name: str, allow_scalar: bool = False) -> np.ndarray:
    """Return ``x`` as a finite float64 (B, m) array: an (m,) vector is shared by every env, a
    (B, m) array gives one per env; (m/2, 2) and (B, m/2, 2) are flattened; a scalar is
    broadcast if ``allow_scalar``."""
    a = np.asarray(x, dtype=np.float64)
    pairs = m % 2 == 0 and m > 0
    shared = a.shape == (m,) or (allow_scalar and a.ndim == 0) or (
        pairs and a.shape == (m // 2, 2))
    if not (shared or a.shape == (B, m) or (pairs and a.shape == (B, m // 2, 2))):
        hint = " or a scalar" if allow_scalar else ""
        raise InvalidInput(f"{name}: expected shape ({m},) or ({B}, {m}){hint}, got {a.shape}")
    if not _all_finite(a):  # before broadcasting: each value once
        raise InvalidInput(f"{name}: contains NaN or inf")
    if a.ndim == 0:
        return np.full((B, m), float(a))
    return np.broadcast_to(a.reshape(-1, m), (B, m)) if shared else a.reshape(B, m)


def as_batch_velocities(v, B: int, n: int, name: str = "v") -> np.ndarray:
    """Return ``v`` as a finite float64 (B, n, 2) array ((B, 2n) accepted), or raise."""
    a = np.asarray(v, dtype=np.float64)
    if a.shape != (B, n, 2):
        if a.shape == (B, 2 * n):
            a = a.reshape(B, n, 2)
        else:
            raise InvalidInput(f"{name}: expected shape ({B}, {n}, 2) (or ({B}, {2 * n})), "
                               f"got {a.shape}")
    if not _all_finite(a):
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a


def single_only(alive) -> None:
    """Raise :class:`InvalidInput` if an ``alive`` mask comes with a single configuration."""
    if alive is not None:
        raise InvalidInput("alive: applies to a batch p (B, n, 2) only; a single configuration "
                           "(n, 2) has every robot alive")
