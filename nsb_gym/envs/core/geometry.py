"""Geometry helpers shared by the missions: start configurations and formation shapes (m, rad)."""

from __future__ import annotations

import numpy as np

from ...controllers.obstacle import KIND_ROBOT
from ...controllers.tasks import _cycled as roll_rows  # np.roll(a, +-1, axis=0), cheaper

__all__ = ["sample_positions", "line_offsets", "polygon_offsets", "obstacle_violation", "norm",
           "roll_rows", "check_inside"]


def norm(x: np.ndarray) -> float:
    """``float(np.linalg.norm(x))`` of a float array, the same arithmetic (the square root of
    ``x . x`` over the flattened array) without its dispatch overhead (small arrays, hot loop)."""
    x = x.ravel(order="K")
    return float(np.sqrt(x.dot(x)))


def sample_positions(rng: np.random.Generator, n: int, box, min_dist: float, avoid=None,
                     avoid_dist: float = 0.0, max_tries: int = 20000) -> np.ndarray:
    """``n`` positions uniform in ``box = (xmin, ymin, xmax, ymax)`` at least ``min_dist`` apart and
    ``avoid_dist`` from the points of ``avoid`` (k, 2) (rejection sampling, deterministic in rng)."""
    x0, y0, x1, y1 = box
    out = np.zeros((0, 2))
    avoid = np.zeros((0, 2)) if avoid is None else np.asarray(avoid, float).reshape(-1, 2)
    for _ in range(max_tries):
        if out.shape[0] == n:
            return out
        q = rng.uniform((x0, y0), (x1, y1))
        if out.shape[0] and np.min(np.hypot(*(out - q).T)) < min_dist:
            continue
        if avoid.shape[0] and np.min(np.hypot(*(avoid - q).T)) < avoid_dist:
            continue
        out = np.vstack([out, q])
    raise ValueError(f"could not place {n} robots {min_dist} m apart in box {box}: enlarge the arena")


def line_offsets(n: int, spacing: float, angle: float) -> np.ndarray:
    """Offsets (n, 2) from the barycenter of a line of ``n`` robots ``spacing`` m apart, rotated by
    ``angle`` rad from the x axis (robot 0 at the negative end)."""
    k = np.arange(n) - (n - 1) / 2.0
    return spacing * k[:, None] * np.array([np.cos(angle), np.sin(angle)])


def polygon_offsets(n: int, radius: float, phase: float = 0.0) -> np.ndarray:
    """Offsets (n, 2) of the vertices of a regular polygon of circumradius ``radius`` m."""
    a = phase + 2 * np.pi * np.arange(n) / n
    return radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def obstacle_violation(task, p) -> float:
    """Largest intrusion ``max(0, d - |p_i - p_o|)`` (m) into the safety distance of the obstacle
    task ``task`` over the vehicles at positions ``p``: 0 when the distance is kept."""
    if p.shape[0] == 0:
        return 0.0
    c = task.closest(p)
    if task.robot_safe_distance == task.safe_distance:
        gap = task.safe_distance - c.dist
    else:
        gap = np.where(c.kind == KIND_ROBOT, task.robot_safe_distance, task.safe_distance) - c.dist
    # the largest finite gap, at least 0 (fmax skips NaN; no obstacle is a gap of -inf)
    return float(np.fmax.reduce(gap, initial=0.0))


def check_inside(positions, arena, radius: float, what: str = "robots") -> None:
    """Raise a clear ``ValueError`` if a disc of ``radius`` m at one of ``positions`` (k, 2) m
    does not lie inside the walls of ``arena = (xmin, ymin, xmax, ymax)`` (their faces are 1 cm
    inside the rectangle)."""
    p = np.asarray(positions, float).reshape(-1, 2)
    x0, y0, x1, y1 = arena
    m = radius + 0.01
    out = (p[:, 0] < x0 + m) | (p[:, 0] > x1 - m) | (p[:, 1] < y0 + m) | (p[:, 1] > y1 - m)
    if out.any():
        raise ValueError(f"{what}: {int(out.sum())} of {p.shape[0]} start outside the arena "
                         f"{tuple(arena)} (first at {p[out][0].round(3).tolist()}): enlarge the "
                         f"arena or use fewer robots")
