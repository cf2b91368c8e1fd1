"""The closest-obstacle searches (Python-float loop, dense, cell grid) give the same floats."""

import numpy as np
import pytest

from nsb_gym.controllers import search as ob


def _fields(c):
    return (c.dist, c.point, c.kind, c.index)


def _assert_same(a, b):
    for x, y in zip(_fields(a), _fields(b), strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert np.ascontiguousarray(x).tobytes() == np.ascontiguousarray(y).tobytes()


def _layouts(n, rng):
    s = int(np.ceil(np.sqrt(n)))
    lattice = np.stack(np.meshgrid(np.arange(s), np.arange(s)), -1).reshape(-1, 2)[:n] * 0.25
    dups = rng.uniform(0, 1, (n, 2))
    dups[n // 2:] = dups[:n - n // 2]  # coincident robots: exact ties
    return [rng.uniform(0, 1.5, (n, 2)), lattice, dups]


@pytest.mark.parametrize("n", [1, 2, 3, 6, 8])
def test_scalar_search_matches_dense(n, monkeypatch):
    rng = np.random.default_rng(n)
    for p in _layouts(n, rng):
        for kp, ks in [(0, 0), (1, 0), (3, 2), (0, 4)]:
            pts = rng.uniform(0, 1.5, (kp, 2))
            seg = rng.uniform(0, 1.5, (ks, 2, 2))
            if kp:
                pts[0] = p[0] + [0.125, 0.0]  # equidistant from robots on the lattice
            if ks > 1:
                seg[1, 0] = seg[0, 1]  # a shared end point: equal distances to two segments
            if ks:
                seg[-1, 1] = seg[-1, 0]  # a zero-length segment
            for robots in (True, False):
                for R, S in [(0.3, 0.25), (np.inf, 0.4), (0.25, np.inf), (np.inf, np.inf)]:
                    args = (p, pts, seg, robots, R, S)
                    fast = ob._closest(*args)
                    monkeypatch.setattr(ob, "_SCALAR_MAX_ROBOTS", 0)
                    dense = ob._closest(*args)
                    monkeypatch.undo()
                    _assert_same(fast, dense)


@pytest.mark.parametrize("n", [96, 300])
def test_grid_search_matches_dense(n, monkeypatch):
    rng = np.random.default_rng(n)
    for p in _layouts(n, rng):
        span = float(p.max()) + 0.5
        pts = rng.uniform(0, span, (6, 2))
        pts[0] = p[1] + [0.125, 0.0]
        seg = rng.uniform(0, span, (4, 2, 2))
        seg[1, 0] = seg[0, 1]
        for robots in (True, False):
            for R, S in [(0.3, 0.25), (0.25, 0.3)]:
                args = (p, pts, seg, robots, R, S)
                grid = ob._closest(*args)
                monkeypatch.setattr(ob, "_GRID_MIN", 10**9)
                monkeypatch.setattr(ob, "_DENSE_ROBOTS_MAX", 10**9)  # no k-d tree: exact ties
                dense = ob._closest(*args)
                monkeypatch.undo()
                _assert_same(grid, dense)
