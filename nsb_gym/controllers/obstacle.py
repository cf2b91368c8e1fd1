r"""Obstacle and collision avoidance task (thesis 4.1.7, eq. 4.25).

Each vehicle takes its *closest* obstacle point :math:`p_o` among point obstacles, the closest points
of segment obstacles and (``avoid_robots=True``) the other robots. The vehicle's task is
:math:`\sigma_{o,i} = |p_i - p_o|`, :math:`\sigma_{o,d} = d`, :math:`J_{o,i} = r_i^T` with
:math:`r_i = (p_i - p_o)/|p_i - p_o|`, so (4.25) :math:`v_{o,i} = \lambda_o (d - |p_i - p_o|) r_i`
and :math:`N_{o,i} = I - r_i r_i^T` on that vehicle.

The task is active for a vehicle iff its closest-obstacle distance is below ``activation_range``
(an absolute distance, not a margin over ``d``). While active the velocity drives the distance to
``d``, pulling in as well as pushing out. The rows are the active vehicles in vehicle order, so the
task dimension ``m`` changes with the geometry and may be 0 (value shape (0,), zero velocity,
identity projector).

Ownership of robot-robot rows. As in the thesis' decentralized implementation, vehicle i commands
only itself: when its closest obstacle is robot j, the position of j enters vehicle i's task as a
measured obstacle point. :meth:`ObstacleAvoidance.jacobian` is therefore the derivative with the
obstacle points held fixed (block-diagonal, r_i^T on vehicle i only), which is what ``velocity`` and
``null_project`` invert. :meth:`ObstacleAvoidance.full_jacobian` adds the exact cross terms
(-r_i^T on vehicle j's columns) for analysis; it equals the finite-difference derivative of
:meth:`value`. A vehicle exactly on its obstacle has an undefined direction: its row is zero (zero
velocity, identity projector), never NaN.
"""

from __future__ import annotations

import numpy as np

from ._validate import as_points, as_positions, as_segments, as_vector
from .errors import TaskDefinitionError
from .tasks import Task, _blocks_to_coo, _blocks_to_dense

__all__ = ["ObstacleAvoidance", "ClosestObstacles", "closest_obstacles", "segment_closest_points",
           "KIND_NONE", "KIND_POINT",
           "KIND_SEGMENT", "KIND_ROBOT"]

KIND_NONE, KIND_POINT, KIND_SEGMENT, KIND_ROBOT = 0, 1, 2, 3
_DENSE_ROBOTS_MAX = 96  # above this many robots, neighbours come from a k-d tree


class ClosestObstacles:
    """Per-vehicle closest obstacle: ``dist`` (n,) m (inf if none), ``point`` (n, 2) m,
    ``kind`` (n,) one of ``KIND_*``, ``index`` (n,) index of the point, segment or robot (-1)."""

    __slots__ = ("dist", "point", "kind", "index")

    def __init__(self, dist, point, kind, index):
        self.dist, self.point, self.kind, self.index = dist, point, kind, index


def _nearest_robots(p: np.ndarray, upper: float):
    """Distance and index of every robot's nearest other robot within ``upper`` (inf / -1 beyond)."""
    n = p.shape[0]
    if n < 2:
        return np.full(n, np.inf), np.full(n, -1)
    if n <= _DENSE_ROBOTS_MAX:
        diff = p[:, None, :] - p[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", diff, diff)
        np.fill_diagonal(d2, np.inf)
        j = d2.argmin(axis=1)
        d = np.sqrt(d2[np.arange(n), j])
        far = ~(d < upper)
        return np.where(far, np.inf, d), np.where(far, -1, j)
    from scipy.spatial import cKDTree

    # k = 1, 2: with coincident robots the tree may list the other robot first and the query
    # point itself second, so take the first neighbour that is not the robot itself
    d, j = cKDTree(p).query(p, k=[1, 2], distance_upper_bound=upper)
    col = (j[:, 0] == np.arange(n)).astype(np.intp)
    d, j = d[np.arange(n), col], j[np.arange(n), col]
    far = ~np.isfinite(d)
    return d, np.where(far, -1, j)


def segment_closest_points(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Closest point (n, k, 2) of each of the k segments (k, 2, 2) to each position (n, 2);
    a zero-length segment's closest point is its end point."""
    a, ab = seg[:, 0, :], seg[:, 1, :] - seg[:, 0, :]
    ab2 = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ijk,jk->ij", p[:, None, :] - a[None, :, :], ab)
    t = np.clip(np.divide(t, ab2, out=np.zeros_like(t), where=ab2 > 0), 0.0, 1.0)
    return a[None, :, :] + t[:, :, None] * ab[None, :, :]


def closest_obstacles(p, points=None, segments=None, avoid_robots=True,
                      robot_range=np.inf) -> ClosestObstacles:
    """Closest obstacle point of every vehicle (thesis 4.1.7: closest obstacle first).

    Args:
        p: (n, 2) vehicle positions in m.
        points: (k, 2) point obstacles in m, or None.
        segments: (k, 2, 2) segment obstacles [[a, b], ...] in m, or None.
        avoid_robots: whether the other vehicles count as obstacles.
        robot_range: other robots farther than this are not searched (m).
    """
    p = as_positions(p)
    pts, seg = as_points(points), as_segments(segments)
    return _closest(p, pts, seg, avoid_robots, robot_range)


def _closest(p, pts, seg, avoid_robots, robot_range, static_range=np.inf) -> ClosestObstacles:
    """Closest obstacle among static ones nearer than ``static_range`` and robots nearer than
    ``robot_range`` (ties: static first)."""
    n = p.shape[0]
    dist = np.full(n, np.inf)
    point = p.copy()
    kind = np.zeros(n, dtype=np.int64)
    index = np.full(n, -1, dtype=np.int64)
    rows = np.arange(n)
    if pts.shape[0]:
        diff = p[:, None, :] - pts[None, :, :]
        d2 = np.einsum("ijk,ijk->ij", diff, diff)
        j = d2.argmin(axis=1)
        d = np.sqrt(d2[rows, j])
        better = d < dist
        dist = np.where(better, d, dist)
        point[better] = pts[j[better]]
        kind[better], index[better] = KIND_POINT, j[better]
    if seg.shape[0]:
        q = segment_closest_points(p, seg)
        diff = p[:, None, :] - q
        d2 = np.einsum("ijk,ijk->ij", diff, diff)
        j = d2.argmin(axis=1)
        d = np.sqrt(d2[rows, j])
        better = d < dist
        dist = np.where(better, d, dist)
        point[better] = q[rows[better], j[better]]
        kind[better], index[better] = KIND_SEGMENT, j[better]
    if np.isfinite(static_range):
        far = ~(dist < static_range)
        dist[far], kind[far], index[far] = np.inf, KIND_NONE, -1
        point[far] = p[far]
    if avoid_robots and n > 1:
        d, j = _nearest_robots(p, robot_range)
        better = d < dist
        dist = np.where(better, d, dist)
        point[better] = p[j[better]]
        kind[better], index[better] = KIND_ROBOT, j[better]
    return ClosestObstacles(dist, point, kind, index)


class _ObstacleState:
    __slots__ = ("n", "closest", "active", "dist", "r")

    def __init__(self, n, closest, active, dist, r):
        self.n, self.closest, self.active, self.dist, self.r = n, closest, active, dist, r


class ObstacleAvoidance(Task):
    """Per-vehicle obstacle and collision avoidance (4.25); see the module docstring.

    Args:
        points: (k, 2) point obstacles in m, or None.
        segments: (k, 2, 2) segment obstacles in m, or None.
        safe_distance: d, the distance the active task drives to (m).
        activation_range: R, the task is active for a vehicle iff its closest-obstacle distance
            is below R (m, absolute). Defaults to ``safe_distance`` (push out only).
        avoid_robots: whether the other vehicles are obstacles.
        robot_safe_distance: d for robot-robot rows (thesis 4.4.3 c: 20 cm between robots, 35 cm
            from the ball); defaults to ``safe_distance``.
        robot_activation_range: R for robot-robot rows; defaults to ``robot_safe_distance`` if that
            is given, else ``activation_range``.
        gain: lambda_o, a scalar (or an (m, m) matrix, m = number of active vehicles).

    ``sigma_d`` may be None (= d, per row by the kind of the closest obstacle), a scalar or an
    (m,) array.
    """

    scalar_sigma_ok = True
    per_vehicle = True

    def __init__(self, points=None, segments=None, safe_distance=0.16, activation_range=None,
                 avoid_robots=True, gain=1.0, robot_safe_distance=None, robot_activation_range=None,
                 **kwargs):
        super().__init__(gain, **kwargs)
        d = float(safe_distance)
        if not (np.isfinite(d) and d > 0):
            raise TaskDefinitionError(f"safe_distance: must be finite and > 0 m, got {safe_distance}")
        r = d if activation_range is None else float(activation_range)
        if not (r > 0) or np.isnan(r):
            raise TaskDefinitionError(f"activation_range: must be > 0 m, got {activation_range}")
        self.safe_distance = d
        self.activation_range = r
        rd = d if robot_safe_distance is None else float(robot_safe_distance)
        if not (np.isfinite(rd) and rd > 0):
            raise TaskDefinitionError(f"robot_safe_distance: must be finite and > 0 m, got {rd}")
        if robot_activation_range is not None:
            rr = float(robot_activation_range)
        else:
            rr = rd if robot_safe_distance is not None else r
        if not (rr > 0) or np.isnan(rr):
            raise TaskDefinitionError(f"robot_activation_range: must be > 0 m, got {rr}")
        self.robot_safe_distance = rd
        self.robot_activation_range = rr
        self.avoid_robots = bool(avoid_robots)
        self.set_obstacles(points, segments)

    def set_obstacles(self, points=None, segments=None) -> None:
        """Replace the point and segment obstacles (copied); e.g. a moving ball each step."""
        self._points = as_points(points)
        self._segments = as_segments(segments)

    @property
    def points(self) -> np.ndarray:
        """Point obstacles, (k, 2) m (a copy)."""
        return self._points.copy()

    @property
    def segments(self) -> np.ndarray:
        """Segment obstacles, (k, 2, 2) m (a copy)."""
        return self._segments.copy()

    def closest(self, p) -> ClosestObstacles:
        """Each vehicle's closest obstacle (robots searched within the activation range)."""
        return _closest(as_positions(p), self._points, self._segments, self.avoid_robots,
                        self.robot_activation_range)

    def active(self, p) -> np.ndarray:
        """Indices of the vehicles whose task is active (its rows, in vehicle order)."""
        return self._prepare(as_positions(p)).active

    def _prepare(self, p):
        c = _closest(p, self._points, self._segments, self.avoid_robots, self.robot_activation_range,
                     self.activation_range)
        active = np.flatnonzero(np.isfinite(c.dist))
        dist = c.dist[active]
        diff = p[active] - c.point[active]
        r = np.divide(diff, dist[:, None], out=np.zeros_like(diff), where=dist[:, None] > 0)
        return _ObstacleState(p.shape[0], c, active, dist, r)

    def _sigma_d(self, sigma_d, m, state):
        if sigma_d is None:
            robot = state.closest.kind[state.active] == KIND_ROBOT
            return np.where(robot, self.robot_safe_distance, self.safe_distance)
        return as_vector(sigma_d, m, "sigma_d", allow_scalar=True)

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return s.dist.copy()

    def _pinv(self, s, x):
        v = np.zeros((s.n, 2))
        if s.active.size:
            # |r_i| is 1 (exact inverse) or 0 (robot on its obstacle: damped to a zero row)
            s2 = np.einsum("ij,ij->i", s.r, s.r)
            v[s.active] = s.r * (x * self._inv_sq(s2))[:, None]
        return v

    def _null(self, s, v):
        if not s.active.size:
            return v.copy()
        out = v.copy()
        va = v[s.active]
        s2 = np.einsum("ij,ij->i", s.r, s.r)
        out[s.active] = va - s.r * (np.einsum("ij,ij->i", s.r, va) * self._inv_sq(s2))[:, None]
        return out

    def _jacobian(self, s):
        rows = np.zeros((s.n, 2))
        rows[s.active] = s.r
        return _blocks_to_dense(rows, s.n)[s.active]

    def full_jacobian(self, p) -> np.ndarray:
        """Exact (m, 2n) derivative of :meth:`value`, including -r_i^T on the columns of the robot
        that is vehicle i's obstacle (analysis only; NSB uses :meth:`jacobian`)."""
        s = self._prepare(as_positions(p))
        J = self._jacobian(s)
        c = s.closest
        for row, i in enumerate(s.active):
            if c.kind[i] == KIND_ROBOT:
                j = c.index[i]
                J[row, 2 * j:2 * j + 2] -= s.r[row]
        return J

    def _coo(self, s, exact):
        m = s.active.size
        r, c, v = _blocks_to_coo(s.r, s.active)
        if exact and m:
            robot = np.flatnonzero(s.closest.kind[s.active] == KIND_ROBOT)
            if robot.size:
                r2, c2, v2 = _blocks_to_coo(-s.r[robot], s.closest.index[s.active[robot]], robot)
                r, c, v = np.concatenate([r, r2]), np.concatenate([c, c2]), np.concatenate([v, v2])
        return r, c, v, m

    def _active_vehicles(self, s, e, tolerance):
        mask = np.zeros(s.n, dtype=bool)
        mask[s.active] = np.abs(e) > tolerance
        return mask

    def __repr__(self) -> str:
        return (f"ObstacleAvoidance(points={self._points.shape[0]}, segments={self._segments.shape[0]}, "
                f"safe_distance={self.safe_distance}, activation_range={self.activation_range}, "
                f"avoid_robots={self.avoid_robots}, gain={self._gain!r})")
