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

Several obstacles at once (options, off by default). Thesis 4.1.7: "a priority among their
avoidance should be defined; a reasonable choice is to assign the currently closest obstacle the
highest priority". ``rank=k`` makes the task take each vehicle's (k+1)-th closest obstacle, so
stacking the tasks of rank 0, 1, 2 gives the next obstacles the next priorities.
``braking=True`` turns the band between d and R into a braking zone: a row there holds its
distance (sigma_d = sigma) and, inside :func:`~nsb_gym.controllers.compose`, exists only while
the velocity composed by the lower levels would shrink the distance, so it never pulls in and
never blocks a robot that leaves. ``set_obstacles(..., point_velocities=)`` feeds a moving
point's measured velocity forward: the row's desired-value derivative gets r_i^T v_o (3.6).

Ownership of robot-robot rows. As in the thesis' decentralized implementation, vehicle i commands
only itself: when its closest obstacle is robot j, the position of j enters vehicle i's task as a
measured obstacle point. :meth:`ObstacleAvoidance.jacobian` is therefore the derivative with the
obstacle points held fixed (block-diagonal, r_i^T on vehicle i only), which is what ``velocity`` and
``null_project`` invert. :meth:`ObstacleAvoidance.full_jacobian` adds the exact cross terms
(-r_i^T on vehicle j's columns) for analysis; it equals the finite-difference derivative of
:meth:`value`. A vehicle exactly on its obstacle has an undefined direction: its row is zero (zero
velocity, identity projector), never NaN.

Search. The task only needs obstacles within the activation ranges, so from ``_GRID_MIN`` robots on
the closest obstacles are found on a cell grid in O(n) (:func:`_closest_grid`: robots sorted by
cell, candidates read from a few contiguous runs, exact distances only for those), with the same
arithmetic as the dense search and hence the same result; robot-robot ties go to the lower index.
Smaller teams, unbounded ranges and degenerate layouts use the dense / k-d tree search, and the
smallest problems (the missions' few robots and obstacles) a loop over Python floats
(:func:`_closest_scalar`, again the same arithmetic), which is several times cheaper than NumPy
calls on arrays of a few elements.
"""

from __future__ import annotations

import math

import numpy as np

from ._validate import as_points, as_positions, as_segments, as_vector
from .errors import InvalidInput, TaskDefinitionError
from .tasks import Task, _as_rows, _blocks_to_coo, _blocks_to_dense, _z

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


_GRID_MIN = 96  # from this many robots on, searches with finite ranges use the cell grid below
_GRID_ROWS = 3  # grid rows per range: cells are w = R (1 + slack) wide and w / _GRID_ROWS high
_GRID_SLACK = 1e-6  # relative margin of the cell width over the range (covers rounding)
_GRID_CELLS = 16  # most grid cells per robot (sparser swarms use the dense / k-d tree search)
_GRID_BUDGET = 48  # most robot-robot candidates per robot (denser swarms use the k-d tree)
_GRID_CHUNK = 1024  # robots per block of the robot-robot candidate table (small temporaries)


class _Statics:
    """Point and segment obstacles as one list of segments [a, a + ab] (a point is a segment of
    length 0, for which the closest-point formula gives the point itself, bit for bit), with the
    grid windows of :func:`_closest_grid` cached per cell size and range."""

    __slots__ = ("k", "kp", "az", "abz", "ab2", "kind", "local", "scale", "_windows")

    def __init__(self, pts, seg):
        a = np.concatenate([pts, seg[:, 0, :]])
        ab = np.concatenate([np.zeros_like(pts), seg[:, 1, :] - seg[:, 0, :]])
        self.k, self.kp = a.shape[0], pts.shape[0]
        self.kind = np.where(np.arange(self.k) < self.kp, KIND_POINT, KIND_SEGMENT)
        self.local = np.arange(self.k) - np.where(self.kind == KIND_SEGMENT, self.kp, 0)
        self.az, self.abz = _z(a).copy(), _z(ab).copy()
        ab2 = ab[:, 0] * ab[:, 0] + ab[:, 1] * ab[:, 1]
        # t = (p - a).ab / |ab|^2 with t = 0 for zero-length segments, as in segment_closest_points
        self.ab2 = np.where(ab2 > 0, ab2, 1.0)
        self.scale = float(np.abs(np.concatenate([a, a + ab])).max(initial=0.0))
        self._windows = {}

    def windows(self, w, h, reach):
        """(3, P) array of (column, first row, last row + 1) and the (P,) obstacle of each of the
        P (obstacle, column) pairs of grid cells (c, r) = [c w, (c + 1) w) x [r h, (r + 1) h)
        (absolute coordinates) that can hold a robot nearer than ``reach`` to the obstacle."""
        key = (w, h, reach)
        out = self._windows.get(key)
        if out is None:
            if len(self._windows) > 8:
                self._windows.clear()
            out = self._windows[key] = self._make_windows(w, h, reach)
        return out

    def _make_windows(self, w, h, reach):
        hs = reach * (1.0 + _GRID_SLACK) + 1e-12 * (self.scale + reach)
        ax, ay, abx, aby = self.az.real, self.az.imag, self.abz.real, self.abz.imag
        bx = ax + abx
        c_first = np.floor((np.minimum(ax, bx) - hs) / w)
        ncol = (np.floor((np.maximum(ax, bx) + hs) / w) - c_first + 1.0).astype(np.intp)
        col = _ragged(np.zeros(self.k, dtype=np.intp), ncol)[0]
        s = np.repeat(np.arange(self.k), ncol)
        c = c_first[s] + col
        # the part of the obstacle whose x is within hs of the column, as a range of t
        ax, ay, abx, aby = ax[s], ay[s], abx[s], aby[s]
        steep = np.abs(abx) <= 1e-12 * np.sqrt(abx * abx + aby * aby)  # points, vertical segments
        inv = np.where(steep, 0.0, 1.0 / np.where(steep, 1.0, abx))
        ta, tb = (c * w - hs - ax) * inv, ((c + 1.0) * w + hs - ax) * inv
        tlo = np.where(steep, 0.0, np.clip(np.minimum(ta, tb), 0.0, 1.0))
        thi = np.where(steep, 1.0, np.clip(np.maximum(ta, tb), 0.0, 1.0))
        ya, yb = ay + tlo * aby, ay + thi * aby
        rlo = np.floor((np.minimum(ya, yb) - hs) / h)
        rhi = np.floor((np.maximum(ya, yb) + hs) / h) + 1.0
        return np.stack([c, rlo, rhi]), s


def _ragged(lo, cnt):
    """Concatenated index ranges [lo_g, lo_g + cnt_g), the start of each range in the result and
    the total length."""
    first = np.cumsum(cnt)
    total = int(first[-1]) if cnt.size else 0
    first -= cnt
    return np.arange(total) + np.repeat(lo - first, cnt), first, total


def _nearest_in_runs(i, zs, zp, op, first, width, reach):
    """Nearest other robot of the robots at sorted positions ``i`` (positions ``zs`` as complex
    numbers) among their three runs of the sorted robots, read as a padded (3 width, m) table:
    run 0 (column cx - 1) backwards from its last entry ``first[0]``, runs 1 (the robot's own
    column, stepping over the robot itself) and 2 (cx + 1) forwards from ``first[1]``,
    ``first[2]``. Entries past a run are other real robots, which cannot change the nearest robot
    within range, or the far-away sentinels at the end of ``zp`` (also reached by negative
    indices); the robot itself only appears in its own run. Returns the distance (the dense
    search's arithmetic) and, for distances below ``reach``, the lowest original index (``op``)
    among exact ties (beyond ``reach`` the index is arbitrary)."""
    m = zs.shape[0]
    jj = first + _run_steps(width)  # (width, 3, m)
    own = jj[:, 1]
    own += own >= i  # from the robot itself on, read one entry further
    jj = jj.reshape(3 * width, m)
    e = zp[jj]
    e -= zs
    d2 = e.real * e.real
    d2 += e.imag * e.imag
    mn = d2.min(axis=0)
    d = np.sqrt(mn)
    near = d < reach
    # usually the nearest robot within reach is a single table entry: read its index directly
    hit = d2 == np.where(near, mn, np.nan)
    if np.count_nonzero(hit) == np.count_nonzero(near):
        return d, op[(hit * jj).sum(axis=0)]
    return d, np.where(d2 == mn, op[jj], op.shape[0]).min(axis=0)


_RUN_STEP = np.array([[-1], [1], [1]])  # run 0 is read backwards
_RUN_STEPS = {}


def _run_steps(width):
    """(width, 3, 1) offsets of the table entries from the start of each run."""
    steps = _RUN_STEPS.get(width)
    if steps is None:
        steps = _RUN_STEPS[width] = np.arange(width)[:, None, None] * _RUN_STEP
    return steps


def _closest_grid(p, st, avoid_robots, robot_range, static_range):
    """:func:`_closest` for finite ranges, O(n) on a cell grid.

    Cells are ``w`` (the robot range, or the static one without robots, plus a relative slack)
    wide and ``h = w / _GRID_ROWS`` high; the robots are sorted by cell (column-major) and a
    table gives each cell's first robot. A robot's neighbours within ``w`` are in its own and the
    two adjacent columns, rows ``r - _GRID_ROWS .. r + _GRID_ROWS``: three contiguous runs of the
    sorted robots, read as a padded table. Each static obstacle's possible robots are likewise a
    few runs (cached per obstacle set). Exact distances are computed only for those candidates,
    with the arithmetic of the dense search, so the result is the same (robot ties: lowest
    index). Returns None when the grid would be much larger than the swarm, the swarm is very
    crowded or the coordinates are too large for the slack; the caller then searches densely.
    """
    n = p.shape[0]
    robots = avoid_robots and n > 1
    q = _GRID_ROWS
    w = (float(robot_range) if robots else float(static_range)) * (1.0 + _GRID_SLACK)
    h = w / q
    z = _z(p)
    cxy = np.divide(p.T, np.array([[w], [h]]), order="C")  # (2, n): column and row of each robot
    np.floor(cxy, out=cxy)
    (cx_lo, cy_lo), (cx_hi, cy_hi) = cxy.min(axis=1).tolist(), cxy.max(axis=1).tolist()
    big = max(-cx_lo, cx_hi + 1.0) * w + max(-cy_lo, cy_hi + 1.0) * h
    if 64.0 * math.ulp(big) > _GRID_SLACK * h:
        return None
    c0, r0 = cx_lo - 1.0, cy_lo - q
    nx, ny = int(cx_hi - c0) + 2, int(cy_hi - r0) + q + 1
    cells = nx * ny
    if cells > _GRID_CELLS * n + 4096:
        return None
    ids = cxy[0] * ny
    ids += cxy[1]
    ids -= c0 * ny + r0
    ids = ids.astype(np.intp)  # cell index, column-major
    order = np.argsort(ids.astype(np.uint16) if cells < 65536 else ids, kind="stable")
    sid = ids[order]
    # first sorted robot of each cell c, i.e. the number of robots in cells < c: sorted robot s
    # is the first of the cells sid[s - 1] + 1 .. sid[s] (a repeat is cheaper than a cumsum)
    bounds = np.empty(n + 2, dtype=np.intp)
    bounds[0], bounds[1:-1], bounds[-1] = -1, sid, cells
    start = np.repeat(np.arange(n + 1), bounds[1:] - bounds[:-1])
    zs = z[order]

    # ---- robots: nearest other robot within robot_range
    if robots:
        off = np.array([-ny - q, -ny + q + 1, -q, q + 1, ny - q, ny + q + 1])
        g = start[sid + off[:, None]]  # (6, n): runs of columns cx - 1, cx, cx + 1
        run = g[1::2] - g[0::2]
        longest = run.max(axis=0)
        # pad to a width that covers all but a few robots; those get a table of their own
        hist = np.bincount(longest).tolist()
        width = narrow = len(hist) - 1
        over = 0  # robots with a run longer than narrow
        while narrow > 1 and over + hist[narrow] <= n >> 5:
            over += hist[narrow]
            narrow -= 1
        wide = np.flatnonzero(longest > narrow) if narrow < width else None
        if 3 * narrow * n + (0 if wide is None else 3 * width * wide.size) > _GRID_BUDGET * n:
            return None
        zp = np.empty(n + width, dtype=np.complex128)  # sorted positions, then sentinels
        zp[:n], zp[n:] = zs, complex(np.inf, np.inf)
        op = np.empty(n + width, dtype=np.intp)
        op[:n], op[n:] = order, n
        first = g[[1, 2, 4]]  # last entry of run 0, first entries of runs 1 and 2
        first[0] -= 1
        reach = float(robot_range)
        if n <= _GRID_CHUNK:
            dr, jr = _nearest_in_runs(np.arange(n), zs, zp, op, first, narrow, reach)
        else:
            dr, jr = np.empty(n), np.empty(n, dtype=np.intp)
            for a in range(0, n, _GRID_CHUNK):  # blocks keep the temporaries small
                b = min(a + _GRID_CHUNK, n)
                dr[a:b], jr[a:b] = _nearest_in_runs(np.arange(a, b), zs[a:b], zp, op,
                                                    first[:, a:b], narrow, reach)
        if wide is not None:
            dr[wide], jr[wide] = _nearest_in_runs(wide, zs[wide], zp, op, first[:, wide], width,
                                                  reach)

    # ---- static obstacles: nearest within static_range; ties: points first, then lower index
    dist = np.full(n, np.inf)
    point = z.copy()
    kind = np.zeros(n, dtype=np.int64)
    index = np.full(n, -1, dtype=np.int64)
    ds = None
    if st.k:
        win, s = st.windows(w, h, float(static_range))
        rel = win - np.array([[c0], [r0], [r0]])
        np.maximum(rel, 0.0, out=rel)
        np.minimum(rel, np.array([[nx - 1], [ny], [ny]]), out=rel)
        rel[0] *= ny
        g = start[(rel[1:] + rel[0]).astype(np.intp)]
        cnt = g[1] - g[0]
        j, _, total = _ragged(g[0], cnt)
        if total:
            s = np.repeat(s, cnt)
            pz = zs[j]
            az, abz = st.az[s], st.abz[s]
            u = pz - az
            t = u.real * abz.real
            t += u.imag * abz.imag
            t /= st.ab2[s]
            np.maximum(t, 0.0, out=t)
            np.minimum(t, 1.0, out=t)
            qz = az + t * abz
            e = pz - qz
            e2 = e.real * e.real
            e2 += e.imag * e.imag
            d = np.sqrt(e2)
            keep = np.flatnonzero(d < static_range)
            if keep.size:
                j, s, e2, d = j[keep], s[keep], e2[keep], d[keep]
                # per robot: nearest by d, then points first, then by d2, then by index (the
                # candidates are in obstacle order and the sort is stable)
                o = np.lexsort((e2, s >= st.kp, d, j))
                jo = j[o]
                first = np.ones(o.size, dtype=bool)
                np.not_equal(jo[1:], jo[:-1], out=first[1:])
                o = o[first]
                jb, sb, db = jo[first], s[o], d[o]
                rows = order[jb]
                dist[rows] = db
                point[rows] = qz[keep[o]]
                kind[rows] = st.kind[sb]
                index[rows] = st.local[sb]
                if robots:
                    ds = np.full(n, float(robot_range))
                    ds[jb] = np.minimum(db, robot_range)
    # ---- robots where nearer than the static obstacle (ties: static)
    if robots:
        if ds is None:
            better = np.flatnonzero(dr < robot_range)
        else:
            better = np.flatnonzero(dr < ds)
        jb = jr[better]
        rows = order[better]
        dist[rows] = dr[better]
        point[rows] = z[jb]
        kind[rows] = KIND_ROBOT
        index[rows] = jb
    return ClosestObstacles(dist, _as_rows(point), kind, index)


_SCALAR_MAX_ROBOTS = 8  # up to this many robots ...
_SCALAR_MAX_PAIRS = 320  # ... and n (n + points + 2 segments) pairs, _closest_scalar is cheapest


def _scalar_sized(n, pts, seg) -> bool:
    """Whether a search of ``n`` robots among ``pts`` and ``seg`` takes the Python-float loop."""
    return n <= _SCALAR_MAX_ROBOTS and n * (n + pts.shape[0] + 2 * seg.shape[0]) <= _SCALAR_MAX_PAIRS


def _closest_scalar(p, pts, seg, avoid_robots, robot_range, static_range) -> ClosestObstacles:
    """:func:`_closest` for a few robots and obstacles, on Python floats: per robot the nearest
    point and the nearest segment point by squared distance (first index on ties), the segment only
    if strictly nearer, both dropped beyond ``static_range``; then the nearest other robot, taken
    within ``robot_range`` if strictly nearer than the static one. The dense search's operations
    in the same order, so the same floats."""
    xy = p.tolist()
    points = pts.tolist()
    segs = []
    for (ax, ay), (bx, by) in seg.tolist():
        abx, aby = bx - ax, by - ay
        segs.append((ax, ay, abx, aby, abx * abx + aby * aby))
    robots = avoid_robots and len(xy) > 1
    n = len(xy)
    dist, point, kind, index = [math.inf] * n, list(xy), [KIND_NONE] * n, [-1] * n
    for i, (x, y) in enumerate(xy):
        d, q, k, j = math.inf, None, KIND_NONE, -1
        best = math.inf
        for jp, (ax, ay) in enumerate(points):
            dx, dy = x - ax, y - ay
            e2 = dx * dx + dy * dy
            if e2 < best:
                best, q, j = e2, (ax, ay), jp
        if j >= 0:
            d, k = math.sqrt(best), KIND_POINT
        best, js = math.inf, -1
        for jq, (ax, ay, abx, aby, ab2) in enumerate(segs):
            t = ((x - ax) * abx + (y - ay) * aby) / ab2 if ab2 > 0 else 0.0
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx, qy = ax + t * abx, ay + t * aby
            dx, dy = x - qx, y - qy
            e2 = dx * dx + dy * dy
            if e2 < best:
                best, qs, js = e2, (qx, qy), jq
        if js >= 0:
            ds = math.sqrt(best)
            if ds < d:
                d, q, k, j = ds, qs, KIND_SEGMENT, js
        if not d < static_range:
            d, k = math.inf, KIND_NONE
        if robots:
            best, jr = math.inf, -1
            for jq, (ox, oy) in enumerate(xy):
                if jq != i:
                    dx, dy = x - ox, y - oy
                    e2 = dx * dx + dy * dy
                    if e2 < best:
                        best, jr = e2, jq
            dr = math.sqrt(best)
            if dr < robot_range and dr < d:
                d, q, k, j = dr, xy[jr], KIND_ROBOT, jr
        if k != KIND_NONE:
            dist[i], point[i], kind[i], index[i] = d, q, k, j
    return ClosestObstacles(np.array(dist), np.array(point), np.array(kind, dtype=np.int64),
                            np.array(index, dtype=np.int64))


def _closest(p, pts, seg, avoid_robots, robot_range, static_range=np.inf,
             statics=None) -> ClosestObstacles:
    """Closest obstacle among static ones nearer than ``static_range`` and robots nearer than
    ``robot_range`` (ties: static first, then the lower index; ``statics``: a :class:`_Statics`
    of ``pts`` and ``seg``, built here if None)."""
    n = p.shape[0]
    if _scalar_sized(n, pts, seg):
        return _closest_scalar(p, pts, seg, avoid_robots, robot_range, static_range)
    if n >= _GRID_MIN:
        robots = avoid_robots and n > 1
        nst = pts.shape[0] + seg.shape[0]
        if ((robots or nst) and (not robots or np.isfinite(robot_range))
                and (not nst or np.isfinite(static_range))):
            st = _Statics(pts, seg) if statics is None else statics
            c = _closest_grid(p, st, avoid_robots, robot_range, static_range)
            if c is not None:
                return c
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


def _norms(diff):
    """|diff| over the last axis as sqrt(dx * dx + dy * dy) (the arithmetic of every search)."""
    dx, dy = diff[..., 0], diff[..., 1]
    return np.sqrt(dx * dx + dy * dy)


def _kth_closest(p, pts, seg, avoid_robots, robot_range, static_range, k) -> ClosestObstacles:
    """The ``k``-th closest obstacle (0 = closest) of every vehicle among the same candidates as
    :func:`_closest` (statics nearer than ``static_range``, robots nearer than ``robot_range``),
    ties by the same rule (static first, then the lower index). O(n (n + statics)) dense up to
    ``_DENSE_ROBOTS_MAX`` robots, robots from a k-d tree above; the missions' few robots take a
    loop over Python floats (:func:`_kth_closest_scalar`, the same arithmetic)."""
    n = p.shape[0]
    if _scalar_sized(n, pts, seg):
        return _kth_closest_scalar(p, pts, seg, avoid_robots, robot_range, static_range, k)
    ds, qs, kinds, idxs = [], [], [], []
    if pts.shape[0]:
        q = np.broadcast_to(pts[None], (n,) + pts.shape)
        ds.append(_norms(p[:, None, :] - q))
        qs.append(q)
        kinds.append(np.full(pts.shape[0], KIND_POINT))
        idxs.append(np.broadcast_to(np.arange(pts.shape[0]), (n, pts.shape[0])))
    if seg.shape[0]:
        q = segment_closest_points(p, seg)
        ds.append(_norms(p[:, None, :] - q))
        qs.append(q)
        kinds.append(np.full(seg.shape[0], KIND_SEGMENT))
        idxs.append(np.broadcast_to(np.arange(seg.shape[0]), (n, seg.shape[0])))
    if ds and np.isfinite(static_range):
        for d in ds:
            d[~(d < static_range)] = np.inf
    if avoid_robots and n > 1:
        if n <= _DENSE_ROBOTS_MAX:
            j = np.broadcast_to(np.arange(n), (n, n))
            d = _norms(p[:, None, :] - p[None, :, :])
            np.fill_diagonal(d, np.inf)
        else:
            from scipy.spatial import cKDTree

            d, j = cKDTree(p).query(p, k=min(n, k + 2), distance_upper_bound=robot_range)
            d, j = d.reshape(n, -1), j.reshape(n, -1)
            d[j == np.arange(n)[:, None]] = np.inf  # the robot itself
            j = np.where(j < n, j, 0)
        d = np.where(d < robot_range, d, np.inf)
        ds.append(d)
        qs.append(p[j])
        kinds.append(np.full(d.shape[1], KIND_ROBOT))
        idxs.append(j)
    dist = np.full(n, np.inf)
    point = p.copy()
    kind = np.zeros(n, dtype=np.int64)
    index = np.full(n, -1, dtype=np.int64)
    if ds:
        D = np.concatenate(ds, axis=1)
        if D.shape[1] > k:
            col = np.argsort(D, axis=1, kind="stable")[:, k]
            rows = np.arange(n)
            d = D[rows, col]
            hit = np.isfinite(d)
            dist[hit] = d[hit]
            point[hit] = np.concatenate(qs, axis=1)[rows, col][hit]
            kind[hit] = np.concatenate(kinds)[col][hit]
            index[hit] = np.concatenate(idxs, axis=1)[rows, col][hit]
    return ClosestObstacles(dist, point, kind, index)


def _kth_closest_scalar(p, pts, seg, avoid_robots, robot_range, static_range, k):
    """:func:`_kth_closest` for a few robots and obstacles, as a loop over Python floats."""
    n = p.shape[0]
    sqrt = math.sqrt
    P, Q = p.tolist(), pts.tolist()
    S = []  # per segment: a, b - a and |b - a|^2
    for (ax, ay), (bx, by) in seg.tolist():
        abx, aby = bx - ax, by - ay
        S.append((ax, ay, abx, aby, abx * abx + aby * aby))
    dist = np.full(n, np.inf)
    point = p.copy()
    kind = np.zeros(n, dtype=np.int64)
    index = np.full(n, -1, dtype=np.int64)
    group_kind = (KIND_POINT, KIND_SEGMENT, KIND_ROBOT)
    for i, (x, y) in enumerate(P):
        cand = []  # (distance, group, index, x, y): ties go to points, segments, then robots
        for j, (qx, qy) in enumerate(Q):
            dx, dy = x - qx, y - qy
            d = sqrt(dx * dx + dy * dy)
            if d < static_range:
                cand.append((d, 0, j, qx, qy))
        for j, (ax, ay, abx, aby, ab2) in enumerate(S):
            t = ((x - ax) * abx + (y - ay) * aby) / ab2 if ab2 > 0 else 0.0
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            qx, qy = ax + t * abx, ay + t * aby
            dx, dy = x - qx, y - qy
            d = sqrt(dx * dx + dy * dy)
            if d < static_range:
                cand.append((d, 1, j, qx, qy))
        if avoid_robots:
            for j, (qx, qy) in enumerate(P):
                if j != i:
                    dx, dy = x - qx, y - qy
                    d = sqrt(dx * dx + dy * dy)
                    if d < robot_range:
                        cand.append((d, 2, j, qx, qy))
        if len(cand) > k:
            cand.sort()
            d, g, j, qx, qy = cand[k]
            dist[i], kind[i], index[i] = d, group_kind[g], j
            point[i, 0], point[i, 1] = qx, qy
    return ClosestObstacles(dist, point, kind, index)


class _ObstacleState:
    __slots__ = ("n", "closest", "active", "dist", "r", "rz", "inv", "ff")

    def __init__(self, n, closest, active, dist, r, inv, ff=None):
        self.n, self.closest, self.active, self.dist, self.r = n, closest, active, dist, r
        self.rz = _z(r)  # the rows r_i as complex numbers
        self.inv = inv  # damped 1 / |r_i|^2 of the active rows
        self.ff = ff  # r_i^T v_o of the rows whose obstacle is a moving point, else None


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
        rank: which obstacle each vehicle takes: 0 the closest (the thesis' task), 1 the second
            closest, ... Thesis 4.1.7 gives simultaneous obstacles priorities by distance, closest
            first: stack the tasks of rank 0, 1, ... as successive priority levels.
        braking: off (default) the thesis' rule above. On, a row whose distance is between d and
            R only *holds* it (sigma_d = the current distance, so no approach and no pull-in),
            and inside :func:`~nsb_gym.controllers.compose` it acts only while the velocity
            composed by the lower-priority levels approaches its obstacle; rows below d push
            out to d as before. Layered and motor schema, which compose no lower velocity,
            keep only the rows below d. This removes the two failure modes of the rule in
            dense traffic: robots entering the safety circle of a second robot (the first one
            only stops them once inside), and pull-in locking pairs at distance d.

    ``sigma_d`` may be None (= d, per row by the kind of the closest obstacle), a scalar or an
    (m,) array.
    """

    scalar_sigma_ok = True
    per_vehicle = True

    def __init__(self, points=None, segments=None, safe_distance=0.16, activation_range=None,
                 avoid_robots=True, gain=1.0, robot_safe_distance=None, robot_activation_range=None,
                 rank=0, braking=False, **kwargs):
        super().__init__(gain, **kwargs)
        if isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 0:
            raise TaskDefinitionError(f"rank: expected an integer >= 0 (0 = closest), got {rank!r}")
        self.rank = int(rank)
        self.braking = bool(braking)
        self.gated = self.braking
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

    def set_obstacles(self, points=None, segments=None, point_velocities=None) -> None:
        """Replace the point and segment obstacles (copied); e.g. a moving ball each step.

        ``point_velocities`` (k, 2) m/s, the measured velocities of the point obstacles, makes
        (3.6) track a moving obstacle: sigma = |p_i - p_o| moves by r_i^T (v_i - v_o), so a row
        whose obstacle is point o adds r_i^T v_o to its desired-value derivative (and, with
        ``braking``, approaches are judged on the relative velocity). None: static points.
        """
        self._points = as_points(points)
        self._segments = as_segments(segments)
        self._statics = None  # built on first use by a large team (see _closest_grid)
        if point_velocities is None:
            self._point_vel = None
        else:
            pv = as_points(point_velocities)
            if pv.shape != self._points.shape:
                raise InvalidInput(f"point_velocities: expected shape {self._points.shape} (one per "
                                   f"point obstacle), got {pv.shape}")
            self._point_vel = pv if np.any(pv) else None

    @property
    def points(self) -> np.ndarray:
        """Point obstacles, (k, 2) m (a copy)."""
        return self._points.copy()

    @property
    def segments(self) -> np.ndarray:
        """Segment obstacles, (k, 2, 2) m (a copy)."""
        return self._segments.copy()

    def closest(self, p) -> ClosestObstacles:
        """Each vehicle's closest obstacle (robots searched within the activation range); with
        ``rank`` k, its (k+1)-th closest."""
        return self._search(as_positions(p), np.inf)

    def _search(self, p, static_range) -> ClosestObstacles:
        """The obstacle of ``rank`` of every vehicle: robots within the robot activation range,
        statics within ``static_range``."""
        if self.rank:
            return _kth_closest(p, self._points, self._segments, self.avoid_robots,
                                self.robot_activation_range, static_range, self.rank)
        if self._statics is None and p.shape[0] >= _GRID_MIN:
            self._statics = _Statics(self._points, self._segments)
        return _closest(p, self._points, self._segments, self.avoid_robots,
                        self.robot_activation_range, static_range, self._statics)

    def active(self, p) -> np.ndarray:
        """Indices of the vehicles whose task is active (its rows, in vehicle order)."""
        return self._prepare(as_positions(p)).active

    def _prepare(self, p):
        c = self._search(p, self.activation_range)
        n = p.shape[0]
        active = np.flatnonzero(c.dist < np.inf)
        dist = c.dist[active]
        dz = _z(p)[active]
        dz -= _z(c.point)[active]
        if dist.all():
            r = np.empty((dist.size, 2))
            rx, ry = r[:, 0], r[:, 1]
            np.divide(dz.real, dist, out=rx)
            np.divide(dz.imag, dist, out=ry)
        else:  # a robot on its obstacle: zero row
            diff = _as_rows(dz)
            r = np.divide(diff, dist[:, None], out=np.zeros_like(diff), where=dist[:, None] > 0)
            rx, ry = r[:, 0], r[:, 1]
        s2 = rx * rx
        s2 += ry * ry
        inv = self._inv_sq(s2)
        ff = None
        if self._point_vel is not None:
            moving = c.kind[active] == KIND_POINT
            if moving.any():
                ff = np.zeros(active.size)
                vo = self._point_vel[c.index[active[moving]]]
                ff[moving] = rx[moving] * vo[:, 0] + ry[moving] * vo[:, 1]
        return _ObstacleState(n, c, active, dist, r, inv, ff)

    def _safe(self, state):
        """d of every active row: a scalar, or per row by the kind of its obstacle."""
        if self.robot_safe_distance == self.safe_distance:
            return self.safe_distance  # broadcast by the error sigma_d - sigma
        robot = state.closest.kind[state.active] == KIND_ROBOT
        return np.where(robot, self.robot_safe_distance, self.safe_distance)

    def _sigma_d(self, sigma_d, m, state):
        if sigma_d is None:
            d = self._safe(state)
            return np.maximum(state.dist, d) if self.braking else d
        return as_vector(sigma_d, m, "sigma_d", allow_scalar=True)

    def _velocity(self, state, sigma_d, sigma_d_dot):
        if state.ff is not None:
            m = state.active.size
            sigma_d_dot = state.ff if sigma_d_dot is None else (
                as_vector(sigma_d_dot, m, "sigma_d_dot", allow_scalar=True) + state.ff)
        return super()._velocity(state, sigma_d, sigma_d_dot)

    def _gate(self, state, sigma_d, v_lower):
        m = state.active.size
        if not m:
            return state, sigma_d
        keep = state.dist < self._safe(state)  # inside d: push out
        # approaching: the row's distance shrinks under the lower levels' velocity
        rate = -state.ff if state.ff is not None else np.zeros(m)
        if v_lower is not None:
            va = np.asarray(v_lower, dtype=np.float64)[state.active]
            rate = rate + va[:, 0] * state.r[:, 0] + va[:, 1] * state.r[:, 1]
        keep |= rate < 0
        if keep.all():
            return state, sigma_d
        if sigma_d is not None and np.ndim(sigma_d) == 1:
            sigma_d = as_vector(sigma_d, m, "sigma_d", allow_scalar=True)[keep]
        gated = _ObstacleState(state.n, state.closest, state.active[keep], state.dist[keep],
                               state.r[keep], state.inv[keep],
                               None if state.ff is None else state.ff[keep])
        return gated, sigma_d

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return s.dist  # a fresh array of the state's own

    def _pinv(self, s, x):
        v = np.zeros(s.n, dtype=np.complex128)
        if s.active.size:
            # |r_i| is 1 (exact inverse) or 0 (robot on its obstacle: damped to a zero row)
            v[s.active] = s.rz * (x * s.inv)
        return v.view(np.float64).reshape(s.n, 2)

    def _null(self, s, v):
        out = np.array(v, dtype=np.float64, order="C")
        if not s.active.size:
            return out
        oz = out.view(np.complex128).reshape(s.n)
        va = oz[s.active].view(np.float64).reshape(-1, 2)
        r = s.r
        jv = va[:, 0] * r[:, 0] + va[:, 1] * r[:, 1]
        oz[s.active] = _z(va) - s.rz * (jv * s.inv)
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
                f"avoid_robots={self.avoid_robots}, gain={self._gain!r}, rank={self.rank}, "
                f"braking={self.braking})")
