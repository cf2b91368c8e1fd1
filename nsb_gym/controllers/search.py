r"""Closest-obstacle search engine of the obstacle avoidance task (thesis 4.1.7, eq. 4.25).

For every vehicle, its closest obstacle point among point obstacles, the closest points of segment
obstacles and (``avoid_robots=True``) the other robots: :func:`closest_obstacles` (public, validates
its input) and :func:`_closest` (internal); :func:`_kth_closest` gives the (k+1)-th closest, which
:class:`~nsb_gym.controllers.obstacle.ObstacleAvoidance` uses for the thesis' priority among
simultaneous obstacles ("the currently closest obstacle the highest priority"). Results are
:class:`ClosestObstacles` (distance, point, ``KIND_*`` and index of the obstacle). Ties go to the
static obstacles (points, then segments), then the robots, then the lower index.

Search. The task only needs obstacles within the activation ranges, so from ``_GRID_MIN`` robots on
the closest obstacles are found on a cell grid in O(n) (:func:`_closest_grid`: robots sorted by
cell, candidates read from a few contiguous runs, exact distances only for those), with the same
arithmetic as the dense search and hence the same result; robot-robot ties go to the lower index.
Smaller teams, unbounded ranges and degenerate layouts use the dense / k-d tree search, and the
smallest problems (the missions' few robots and obstacles) a loop over Python floats
(:func:`_closest_scalar`, again the same arithmetic), which is several times cheaper than NumPy
calls on arrays of a few elements.

Batches. :func:`closest_obstacles_batch` searches B configurations of n robot slots at once,
``p`` (B, n, 2) with ``alive`` (B, n) (lost robots keep their slot): env b's result is the single
search of ``p[b][alive[b]]``, the same floats and ties, with robot indices in slot numbers; dead
robots are neither searchers (dist inf, ``KIND_NONE``) nor candidates. Obstacles are shared by
every env ((k, 2) points, (k, 2, 2) segments) or per env ((B, k, 2), (B, k, 2, 2)). Up to
``_DENSE_ROBOTS_MAX`` slots one pass of NumPy calls searches dense (B, n, n + k) candidate tables
(in env chunks of at most ``_BATCH_CELLS`` cells); above, the batch is a loop over envs of the
single search, whose cell grid and k-d tree are O(n) / O(n log n) per env.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_alive, as_batch_positions, as_points, as_positions, as_segments
from .errors import InvalidInput
from .tasks import _as_rows, _z

__all__ = ["ClosestObstacles", "closest_obstacles", "closest_obstacles_batch",
           "segment_closest_points", "KIND_NONE", "KIND_POINT", "KIND_SEGMENT", "KIND_ROBOT"]

KIND_NONE, KIND_POINT, KIND_SEGMENT, KIND_ROBOT = 0, 1, 2, 3
_DENSE_ROBOTS_MAX = 96  # above this many robots, neighbours come from a k-d tree


class ClosestObstacles:
    """Per-vehicle closest obstacle: ``dist`` (n,) m (inf if none), ``point`` (n, 2) m,
    ``kind`` (n,) one of ``KIND_*``, ``index`` (n,) index of the point, segment or robot (-1)."""

    __slots__ = ("dist", "point", "kind", "index")

    def __init__(self, dist: np.ndarray, point: np.ndarray, kind: np.ndarray,
                 index: np.ndarray) -> None:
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


def closest_obstacles(p: ArrayLike, points: ArrayLike | None = None,
                      segments: ArrayLike | None = None, avoid_robots: bool = True,
                      robot_range: float = np.inf) -> ClosestObstacles:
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
_RUN_STEPS: dict[int, np.ndarray] = {}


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


# ------------------------------------------------------------------------------------ batches
# (see "Batches" in the module docstring) The dense batched search repeats the operations of
# _closest_scalar / _closest / _kth_closest in the same order on (B, n, k) tables, so every env
# gets the single search's floats bit for bit.
_BATCH_CELLS = 1 << 21  # most (env, robot, candidate) cells per pass (memory), else env chunks


def closest_obstacles_batch(p, alive=None, points=None, segments=None, avoid_robots=True,
                            robot_range=np.inf, static_range=np.inf,
                            rank=0) -> ClosestObstacles:
    """Batched :func:`closest_obstacles` (and with ``rank`` k, the (k+1)-th closest obstacle).

    Args:
        p: (B, n, 2) robot positions in m (dead slots: any finite value).
        alive: (B, n) bool, the robots in the arena (None: all).
        points: (k, 2) point obstacles shared by every env, (B, k, 2) one set per env, or None.
        segments: (k, 2, 2) segments shared by every env, (B, k, 2, 2) per env, or None.
        avoid_robots: whether the other (alive) robots count as obstacles.
        robot_range: other robots at this distance or farther are not candidates (m).
        static_range: static obstacles at this distance or farther are not candidates (m).
        rank: 0 the closest obstacle, 1 the second closest, ...

    Returns:
        :class:`ClosestObstacles` with fields ``dist`` (B, n) (inf: none), ``point`` (B, n, 2),
        ``kind`` (B, n) and ``index`` (B, n) (a robot obstacle's *slot* index); env b equals the
        single search of the alive robots of env b.
    """
    p = as_batch_positions(p)
    B = p.shape[0]
    alive = as_alive(alive, p.shape[:2])
    pts, seg = _batch_statics(as_env_points(points), as_env_segments(segments), B)
    if isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 0:
        raise InvalidInput(f"rank: expected an integer >= 0 (0 = closest), got {rank!r}")
    return _closest_batch(p, alive, pts, seg, bool(avoid_robots), float(robot_range),
                          float(static_range), int(rank))


def as_env_points(points, name: str = "points") -> np.ndarray:
    """Point obstacles: (k, 2) shared by every env, or (B, k, 2), one set per env.

    The shared forms are checked by :func:`as_points`; an empty set is the shared (0, 2).
    """
    if points is not None:
        a = np.asarray(points, dtype=np.float64)
        if a.ndim >= 3:
            if a.ndim != 3 or a.shape[2] != 2 or a.shape[0] < 1:
                raise InvalidInput(f"{name}: expected (k, 2) points shared by every env or "
                                   f"(B, k, 2), one set per env, in m; got shape {a.shape}")
            if not np.isfinite(a).all():
                raise InvalidInput(f"{name}: contains NaN or inf")
            return a.copy() if a.shape[1] else np.zeros((0, 2))
    return as_points(points, name)


def as_env_segments(segments, name: str = "segments") -> np.ndarray:
    """Segment obstacles: (k, 2, 2) shared by every env, or (B, k, 2, 2), one set per env.

    The shared forms are checked by :func:`as_segments`; an empty set is the shared (0, 2, 2).
    """
    if segments is not None:
        a = np.asarray(segments, dtype=np.float64)
        if a.ndim >= 4:
            if a.ndim != 4 or a.shape[2:] != (2, 2) or a.shape[0] < 1:
                raise InvalidInput(f"{name}: expected (k, 2, 2) segments [[a, b], ...] shared by "
                                   f"every env or (B, k, 2, 2), one set per env, in m; got shape "
                                   f"{a.shape}")
            if not np.isfinite(a).all():
                raise InvalidInput(f"{name}: contains NaN or inf")
            return a.copy() if a.shape[1] else np.zeros((0, 2, 2))
    return as_segments(segments, name)


def _batch_statics(pts, seg, B):
    """(Bp, kp, 2) points and (Bs, ks, 2, 2) segments, Bp, Bs in {1, B} (1: shared)."""
    pts = pts[None] if pts.ndim == 2 else pts
    seg = seg[None] if seg.ndim == 3 else seg
    for a, name in ((pts, "points"), (seg, "segments")):
        if a.shape[0] not in (1, B):
            raise InvalidInput(f"{name}: per-env obstacles for B = {a.shape[0]} envs, but the "
                               f"batch has B = {B}")
    return pts, seg


def _closest_batch(p, alive, pts, seg, avoid_robots, robot_range, static_range, rank,
                   statics=None, cache=None) -> ClosestObstacles:
    """:func:`closest_obstacles_batch` on validated input.

    ``pts`` (Bp, kp, 2) and ``seg`` (Bs, ks, 2, 2) with Bp, Bs in {1, B}; ``statics``: a
    :class:`_Statics` of shared obstacles for the per-env fallback of large teams (built there
    if None); ``cache``: a dict living for one evaluation of a stack at ``p`` (a composition's
    ``shared``), where the searches of its obstacle levels share their candidate tables.
    """
    B, n = alive.shape
    if n > _DENSE_ROBOTS_MAX or B == 1:  # one env: the single search (its Python-float path)
        return _closest_batch_loop(p, alive, pts, seg, avoid_robots, robot_range, static_range,
                                   rank, statics)
    k = pts.shape[1] + seg.shape[1] + n
    step = max(1, _BATCH_CELLS // (n * k))
    if B <= step:
        return _closest_dense_b(p, alive, pts, seg, avoid_robots, robot_range, static_range, rank,
                                cache)
    parts = []
    for a in range(0, B, step):  # chunks of envs bound the (B, n, n + k) temporaries
        b = min(a + step, B)
        parts.append(_closest_dense_b(p[a:b], alive[a:b], pts if pts.shape[0] == 1 else pts[a:b],
                                      seg if seg.shape[0] == 1 else seg[a:b], avoid_robots,
                                      robot_range, static_range, rank))
    return ClosestObstacles(*(np.concatenate([getattr(c, f) for c in parts])
                              for f in ClosestObstacles.__slots__))


def _closest_batch_loop(p, alive, pts, seg, avoid_robots, robot_range, static_range, rank,
                        statics):
    """The batched search as a loop over envs of the single search (large teams).

    :func:`_closest` (with its cell grid and k-d tree) or :func:`_kth_closest` per env, for
    teams above ``_DENSE_ROBOTS_MAX`` slots, where the dense (B, n, n) tables would be large and
    the single paths are O(n) or O(n log n) per env anyway.
    """
    B, n = alive.shape
    dist = np.full((B, n), np.inf)
    point = p.copy()
    kind = np.zeros((B, n), dtype=np.int64)
    index = np.full((B, n), -1, dtype=np.int64)
    shared = pts.shape[0] == 1 and seg.shape[0] == 1
    for b in range(B):
        idx = np.flatnonzero(alive[b])
        if not idx.size:
            continue
        pb = np.ascontiguousarray(p[b, idx])
        pts_b, seg_b = pts[0 if pts.shape[0] == 1 else b], seg[0 if seg.shape[0] == 1 else b]
        if rank:
            c = _kth_closest(pb, pts_b, seg_b, avoid_robots, robot_range, static_range, rank)
        else:
            if shared and statics is None and idx.size >= _GRID_MIN:
                statics = _Statics(pts_b, seg_b)
            c = _closest(pb, pts_b, seg_b, avoid_robots, robot_range, static_range,
                         statics if shared else None)
        dist[b, idx], point[b, idx], kind[b, idx] = c.dist, c.point, c.kind
        robot = c.kind == KIND_ROBOT
        index[b, idx] = np.where(robot, idx[np.where(robot, c.index, 0)], c.index)
    return ClosestObstacles(dist, point, kind, index)


def _pick(a, j):
    """``a[b, i, j[b, i]]`` of a (B', n', K) array broadcast to j's (B, n)."""
    return np.take_along_axis(np.broadcast_to(a, j.shape + a.shape[2:]), j[..., None], 2)[..., 0]


def _robot_sq_table(x, y, alive, cache):
    """(B, n, n) squared robot-robot distances, inf for the robot itself and dead robots
    (computed once per ``cache``, i.e. once per stack evaluation; read-only)."""
    e2 = None if cache is None else cache.get("search.robot_e2")
    if e2 is None:
        B, n = alive.shape
        dx, dy = x[:, :, None] - x[:, None, :], y[:, :, None] - y[:, None, :]
        e2 = dx * dx + dy * dy
        e2.reshape(B, n * n)[:, ::n + 1] = np.inf  # the robot itself
        np.copyto(e2, np.inf, where=~alive[:, None, :])  # dead robots are no obstacles
        if cache is not None:
            cache["search.robot_e2"] = e2
    return e2


def _closest_dense_b(p, alive, pts, seg, avoid_robots, robot_range, static_range, rank,
                     cache=None):
    """The dense batched search, one pass of NumPy calls over (B, n, candidates) tables.

    Rank 0 is :func:`_closest`'s rule: the nearest point and the nearest segment point by
    squared distance (first index on ties), the segment only if strictly nearer, both dropped
    unless nearer than ``static_range``; then the nearest other robot by squared distance, taken
    if nearer than ``robot_range`` and strictly nearer than the static one. Rank k > 0 is
    :func:`_kth_closest`'s: column k of a stable sort of the distances to the candidates
    [points, segments, robots]. Both with :func:`_closest_scalar`'s arithmetic. With a
    ``cache``, the robot-robot table and the sorted candidate table of the ranks k > 0 are
    computed once for all the levels that search the same obstacles with the same ranges.
    """
    B, n = alive.shape
    key = None
    if rank and cache is not None:
        key = ("search.sorted", avoid_robots, robot_range, static_range)
        hit = cache.get(key)
        if hit is not None and np.array_equal(hit[0], pts) and np.array_equal(hit[1], seg):
            return _kth_of_sorted(p, hit[2], rank)
    x, y = np.ascontiguousarray(p[..., 0]), np.ascontiguousarray(p[..., 1])
    x3, y3 = x[:, :, None], y[:, :, None]
    robots = avoid_robots and n > 1
    kp, ks = pts.shape[1], seg.shape[1]
    d_cols, x_cols, y_cols, kinds, idxs = [], [], [], [], []  # candidate tables (rank > 0)
    dist = np.full((B, n), np.inf)
    qx, qy = x.copy(), y.copy()
    kind = np.zeros((B, n), dtype=np.int64)
    index = np.full((B, n), -1, dtype=np.int64)
    if kp:
        px, py = pts[:, None, :, 0], pts[:, None, :, 1]  # (Bp, 1, kp)
        dx, dy = x3 - px, y3 - py
        e2 = dx * dx + dy * dy
        if rank:
            d_cols.append(np.sqrt(e2))
            x_cols.append(np.broadcast_to(px, e2.shape))
            y_cols.append(np.broadcast_to(py, e2.shape))
        else:
            j = e2.argmin(axis=2)
            dist = np.sqrt(_pick(e2, j))
            qx, qy = _pick(px, j), _pick(py, j)
            kind[:] = KIND_POINT
            index = j
    if ks:
        ax, ay = seg[:, None, :, 0, 0], seg[:, None, :, 0, 1]  # (Bs, 1, ks)
        abx, aby = seg[:, None, :, 1, 0] - ax, seg[:, None, :, 1, 1] - ay
        ab2 = abx * abx + aby * aby
        t = (x3 - ax) * abx + (y3 - ay) * aby
        t = np.divide(t, ab2, out=np.zeros_like(t), where=ab2 > 0)
        np.clip(t, 0.0, 1.0, out=t)
        sx, sy = ax + t * abx, ay + t * aby
        dx, dy = x3 - sx, y3 - sy
        e2 = dx * dx + dy * dy
        if rank:
            d_cols.append(np.sqrt(e2))
            x_cols.append(sx)
            y_cols.append(sy)
        else:
            j = e2.argmin(axis=2)
            ds = np.sqrt(_pick(e2, j))
            better = ds < dist
            dist = np.where(better, ds, dist)
            qx, qy = np.where(better, _pick(sx, j), qx), np.where(better, _pick(sy, j), qy)
            kind[better], index[better] = KIND_SEGMENT, j[better]
    if rank:
        for d in d_cols:
            d[~(d < static_range)] = np.inf
        kinds += [np.full(kp, KIND_POINT), np.full(ks, KIND_SEGMENT)]
        idxs += [np.arange(kp), np.arange(ks)]
    else:
        far = ~(dist < static_range)
        dist[far], kind[far], index[far] = np.inf, KIND_NONE, -1
        qx, qy = np.where(far, x, qx), np.where(far, y, qy)
    if robots:
        e2 = _robot_sq_table(x, y, alive, cache)
        if rank:
            d = np.sqrt(e2)
            d[~(d < robot_range)] = np.inf
            d_cols.append(d)
            x_cols.append(np.broadcast_to(x[:, None, :], e2.shape))
            y_cols.append(np.broadcast_to(y[:, None, :], e2.shape))
            kinds.append(np.full(n, KIND_ROBOT))
            idxs.append(np.arange(n))
        else:
            j = e2.argmin(axis=2)
            dr = np.sqrt(_pick(e2, j))
            better = (dr < robot_range) & (dr < dist)
            dist = np.where(better, dr, dist)
            qx = np.where(better, np.take_along_axis(x, j, 1), qx)
            qy = np.where(better, np.take_along_axis(y, j, 1), qy)
            kind[better], index[better] = KIND_ROBOT, j[better]
    if rank:
        table = None
        if d_cols:
            D = np.concatenate(d_cols, axis=2)
            D[~alive] = np.inf
            table = (D, np.argsort(D, axis=2, kind="stable"), np.concatenate(x_cols, axis=2),
                     np.concatenate(y_cols, axis=2), np.concatenate(kinds), np.concatenate(idxs))
        if key is not None:
            cache[key] = (pts, seg, table)
        return _kth_of_sorted(p, table, rank)
    else:
        dead = ~alive
        if dead.any():
            dist[dead], kind[dead], index[dead] = np.inf, KIND_NONE, -1
            qx, qy = np.where(dead, x, qx), np.where(dead, y, qy)
    return ClosestObstacles(dist, np.stack([qx, qy], axis=-1), kind, index)


def _kth_of_sorted(p, table, rank) -> ClosestObstacles:
    """Column ``rank`` of a sorted candidate table (D, order, x, y, kinds, indices) of
    :func:`_closest_dense_b` (None: no candidate)."""
    B, n = p.shape[:2]
    dist = np.full((B, n), np.inf)
    qx, qy = p[..., 0].copy(), p[..., 1].copy()
    kind = np.zeros((B, n), dtype=np.int64)
    index = np.full((B, n), -1, dtype=np.int64)
    if table is not None and table[0].shape[2] > rank:
        D, order, xc, yc, kinds, idxs = table
        col = order[..., rank]
        d = _pick(D, col)
        hit = np.isfinite(d)
        dist[hit] = d[hit]
        qx[hit] = _pick(xc, col)[hit]
        qy[hit] = _pick(yc, col)[hit]
        kind[hit] = kinds[col][hit]
        index[hit] = idxs[col][hit]
    return ClosestObstacles(dist, np.stack([qx, qy], axis=-1), kind, index)
