"""Batched obstacle search and ObstacleAvoidance against the single-configuration calls.

Env b of a batch ``p`` (B, n, 2) with ``alive`` (B, n) must give the single call on
``p[b][alive[b]]``: the rows (one slot per robot) that exist, their values and errors, the
velocity, the null-space projection, the braking gate and the layered selection, to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import FEW, PROPS
from hypothesis import given
from hypothesis import strategies as st

from nsb_gym.controllers import (
    Barycenter,
    InvalidInput,
    ObstacleAvoidance,
    TaskDefinitionError,
    compose,
    layered,
    motor_schema,
)
from nsb_gym.controllers import search as sr
from nsb_gym.controllers.search import KIND_NONE, KIND_ROBOT, closest_obstacles_batch

SEEDS = st.integers(0, 2**32 - 1)
TOL = 1e-12


def _alive(rng, B, n):
    alive = rng.random((B, n)) < rng.uniform(0.5, 1.0)
    if B > 1 and rng.random() < 0.3:
        alive[0] = False  # an env with every robot lost
    if B > 2 and rng.random() < 0.3:
        alive[1] = False
        alive[1, rng.integers(n)] = True  # an env with one robot
    return alive


def _scene(rng, B, n):
    """Positions, alive mask and obstacles (shared or per env) with exact ties and contacts."""
    p = rng.uniform(0.0, 1.2, (B, n, 2))
    if n > 1 and rng.random() < 0.3:
        p[:, 1] = p[:, 0]  # coincident robots
    alive = _alive(rng, B, n)
    kp, ks = int(rng.integers(0, 3)), int(rng.integers(0, 3))
    per_pts, per_seg = bool(rng.integers(2)), bool(rng.integers(2))
    pts = rng.uniform(0.0, 1.2, ((B,) if per_pts else ()) + (kp, 2))
    a = rng.uniform(0.0, 1.2, ((B,) if per_seg else ()) + (ks, 2))
    seg = np.stack([a, a + rng.uniform(-0.4, 0.4, a.shape)], axis=-2)
    if kp and rng.random() < 0.3:  # a robot exactly on a point obstacle
        pts[..., 0, :] = p[:, -1] if per_pts else p[0, -1]
    if ks and rng.random() < 0.3:  # a robot exactly on a segment's end point
        seg[..., 0, 0, :] = p[:, 0] if per_seg else p[0, 0]
    if ks and rng.random() < 0.2:
        seg[..., -1, 1, :] = seg[..., -1, 0, :]  # a zero-length segment
    pv = None
    if kp and rng.random() < 0.5:
        pv = rng.normal(0.0, 0.3, pts.shape)
    return p, alive, pts, seg, pv


def _task_kwargs(rng):
    d = float(rng.uniform(0.1, 0.3))
    kw = dict(safe_distance=d, activation_range=d * float(rng.choice([1.0, 1.5, 3.0])),
              avoid_robots=bool(rng.random() < 0.8), rank=int(rng.integers(0, 3)),
              braking=bool(rng.integers(2)), gain=float(rng.uniform(0.5, 3.0)))
    if rng.random() < 0.5:
        kw["robot_safe_distance"] = float(rng.uniform(0.05, 0.25))
    if rng.random() < 0.3:
        kw["robot_activation_range"] = float(rng.uniform(0.1, 0.5))
    return kw


def _env(a, b, nd):
    """Env b's part of a shared (ndim nd) or per-env (ndim nd + 1) obstacle array."""
    return None if a is None else (a[b] if a.ndim == nd + 1 else a)


def _singles(kw, B, pts, seg, pv):
    tasks = []
    for b in range(B):
        t = ObstacleAvoidance(**kw)
        t.set_obstacles(_env(pts, b, 2), _env(seg, b, 3), _env(pv, b, 2))
        tasks.append(t)
    return tasks


def _batch_task(kw, pts, seg, pv):
    t = ObstacleAvoidance(**kw)
    t.set_obstacles(pts, seg, pv)
    return t


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=0, atol=TOL)


def _check_search(c, p, alive, pts, seg, robots, R, S, rank):
    B = p.shape[0]
    for b in range(B):
        idx = np.flatnonzero(alive[b])
        dead = ~alive[b]
        assert np.isinf(c.dist[b, dead]).all() and (c.kind[b, dead] == KIND_NONE).all()
        assert (c.index[b, dead] == -1).all()
        if not idx.size:
            continue
        args = (p[b, idx], _env(pts, b, 2).reshape(-1, 2), _env(seg, b, 3).reshape(-1, 2, 2),
                robots, R, S)
        s = sr._kth_closest(*args, rank) if rank else sr._closest(*args)
        robot = s.kind == KIND_ROBOT
        index = np.where(robot, idx[np.where(robot, s.index, 0)], s.index)  # slot numbers
        np.testing.assert_array_equal(c.kind[b, idx], s.kind)
        np.testing.assert_array_equal(c.index[b, idx], index)
        np.testing.assert_array_equal(c.dist[b, idx], s.dist)  # the same arithmetic: exact
        np.testing.assert_array_equal(c.point[b, idx], s.point)


# ----------------------------------------------------------------------------- search
@PROPS
@given(seed=SEEDS, B=st.integers(1, 6), n=st.integers(1, 9), rank=st.integers(0, 2))
def test_batched_search_is_the_single_search(seed, B, n, rank):
    rng = np.random.default_rng(seed)
    p, alive, pts, seg, _ = _scene(rng, B, n)
    robots = bool(rng.random() < 0.8)
    R, S = [(np.inf, np.inf), (0.3, 0.5), (0.5, 0.2), (0.25, np.inf)][int(rng.integers(4))]
    c = closest_obstacles_batch(p, alive, pts, seg, robots, R, S, rank)
    assert c.dist.shape == (B, n) and c.point.shape == (B, n, 2)
    _check_search(c, p, alive, pts, seg, robots, R, S, rank)


@pytest.mark.parametrize("n", [12, 40, 96, 97, 130])
@pytest.mark.parametrize("rank", [0, 1])
def test_batched_search_large_teams(n, rank):
    """The dense batched path up to _DENSE_ROBOTS_MAX slots (the single call takes the cell
    grid at 96), the per-env loop over the single search above."""
    rng = np.random.default_rng(n + 7 * rank)
    B = 3
    p = rng.uniform(0.0, 2.5, (B, n, 2))
    p[1, n // 2:] = p[1, :n - n // 2]  # coincident robots: exact ties
    alive = rng.random((B, n)) < 0.9
    alive[2] = True
    pts = rng.uniform(0.0, 2.5, (B, 2, 2))
    seg = rng.uniform(0.0, 2.5, (3, 2, 2))
    for R, S in [(0.3, 0.25), (np.inf, np.inf)]:
        c = closest_obstacles_batch(p, alive, pts, seg, True, R, S, rank)
        _check_search(c, p, alive, pts, seg, True, R, S, rank)


def test_batched_search_chunks_many_envs(monkeypatch):
    rng = np.random.default_rng(3)
    p, alive, pts, seg, _ = _scene(rng, 7, 5)
    whole = closest_obstacles_batch(p, alive, pts, seg, True, 0.4, 0.5, 1)
    monkeypatch.setattr(sr, "_BATCH_CELLS", 1)  # one env per pass
    parts = closest_obstacles_batch(p, alive, pts, seg, True, 0.4, 0.5, 1)
    for f in ("dist", "point", "kind", "index"):
        np.testing.assert_array_equal(getattr(whole, f), getattr(parts, f))


def test_rank_zero_ties_follow_the_closest_rule():
    """Exact ties: point before segment before robot, lower index first."""
    p = np.array([[[0.0, 0.0], [0.1, 0.0], [-0.1, 0.0], [0.0, 0.1]]])
    pts = np.array([[0.0, -0.1], [0.0, -0.1]])  # two equal points, at the robots' distance
    seg = np.array([[[-1.0, 0.1], [1.0, 0.1]]])  # segment through robot 3
    for rank in (0, 1, 2):
        for alive in (np.ones((1, 4), bool), np.array([[True, False, True, True]])):
            c = closest_obstacles_batch(p, alive, pts, seg, True, np.inf, np.inf, rank)
            _check_search(c, p, alive, pts, seg, True, np.inf, np.inf, rank)
    c = closest_obstacles_batch(p, None, pts, seg, True, np.inf, np.inf, 0)
    assert c.kind[0, 0] == sr.KIND_POINT and c.index[0, 0] == 0


# ----------------------------------------------------------------------------- task
def _compare_task(t, singles, p, alive, rng):
    B, n = alive.shape
    s = t._prepare_b(p, alive, {})
    sd_b = rng.uniform(0.05, 0.3, (B, n))
    sdd_b = rng.normal(0.0, 0.1, (B, n))
    v_in = rng.normal(0.0, 1.0, (B, n, 2))
    val = t.value(p, alive=alive)
    err = t.error(p, None, alive=alive)
    vel = t.velocity(p, None, alive=alive)
    vel_sd = t.velocity(p, sd_b, sdd_b, alive=alive)
    vel_scalar = t.velocity(p, 0.2, 0.05, alive=alive)
    nul = t.null_project(p, v_in, alive=alive)
    rows = t.active(p, alive=alive)
    assert val.shape == err.shape == rows.shape == (B, n) and vel.shape == nul.shape == (B, n, 2)
    assert np.isfinite(val).all() and np.isfinite(vel).all() and np.isfinite(nul).all()
    assert not rows[~alive].any()
    for b in range(B):
        idx = np.flatnonzero(alive[b])
        dead = ~alive[b]
        np.testing.assert_array_equal(vel[b, dead], 0.0)
        np.testing.assert_array_equal(nul[b, dead], v_in[b, dead])
        np.testing.assert_array_equal(err[b, ~rows[b]], 0.0)
        if not idx.size:
            assert not rows[b].any()
            continue
        t1, q = singles[b], p[b, idx]
        s1 = t1._prepare(q)
        slots = idx[s1.active]
        np.testing.assert_array_equal(np.flatnonzero(rows[b]), slots)
        _close(val[b, slots], t1.value(q))
        _close(err[b, slots], t1.error(q, None))
        _close(vel[b, idx], t1.velocity(q, None))
        _close(vel_sd[b, idx], t1.velocity(q, sd_b[b, slots], sdd_b[b, slots]))
        _close(vel_scalar[b, idx], t1.velocity(q, 0.2, 0.05))
        _close(nul[b, idx], t1.null_project(q, v_in[b, idx]))
        # the braking gate given the velocity composed below, then velocity and projection
        v_low = rng.normal(0.0, 0.3, (B, n, 2))
        g, _ = t._gate_b(s, None, v_low)
        g1, _ = t1._gate(s1, None, v_low[b, idx])
        np.testing.assert_array_equal(np.flatnonzero(g.rows[b]), idx[g1.active])
        vg, _, eg = t._velocity_b(g, None, None)
        vg1, _, eg1 = t1._velocity(g1, None, None)
        _close(vg[b, idx], vg1)
        _close(eg[b, idx[g1.active]], eg1)
        _close(t._null_b(g, v_in)[b, idx], t1._null(g1, v_in[b, idx]))
        g0, _ = t._gate_b(s, None, None)  # layered / motor schema: no lower velocity
        g01, _ = t1._gate(s1, None, None)
        np.testing.assert_array_equal(np.flatnonzero(g0.rows[b]), idx[g01.active])
        # the layered selection
        e = t._velocity_b(s, None, None)[2]
        e1 = t1._velocity(s1, None, None)[2]
        for tol in (1e-3, 0.05):
            act = t._active_vehicles_b(s, e, tol)
            assert not act[b, dead].any()
            np.testing.assert_array_equal(act[b, idx], t1._active_vehicles(s1, e1, tol))


@PROPS
@given(seed=SEEDS, B=st.integers(1, 6), n=st.integers(1, 9))
def test_batched_task_is_the_single_task(seed, B, n):
    rng = np.random.default_rng(seed)
    p, alive, pts, seg, pv = _scene(rng, B, n)
    kw = _task_kwargs(rng)
    t = _batch_task(kw, pts, seg, pv)
    _compare_task(t, _singles(kw, B, pts, seg, pv), p, alive, rng)


@FEW
@given(seed=SEEDS, B=st.integers(1, 4), n=st.integers(10, 30))
def test_batched_task_dense_arrays(seed, B, n):
    """Teams past the Python-float search of the single path (dense single search)."""
    rng = np.random.default_rng(seed)
    p, alive, pts, seg, pv = _scene(rng, B, n)
    p *= 2.0
    kw = _task_kwargs(rng)
    t = _batch_task(kw, pts, seg, pv)
    _compare_task(t, _singles(kw, B, pts, seg, pv), p, alive, rng)


def test_robot_on_its_obstacle_and_coincident_robots_give_zero_rows():
    p = np.array([[[0.0, 0.0], [0.0, 0.0], [0.5, 0.5]], [[1.0, 1.0], [2.0, 2.0], [0.5, 0.5]]])
    pts = np.array([[[0.5, 0.5]], [[0.5, 0.5]]])  # robot 2 exactly on each env's ball
    t = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3)
    t.set_obstacles(points=pts, point_velocities=np.full((2, 1, 2), 0.1))
    s = t._prepare_b(p, np.ones((2, 3), bool), {})
    assert s.rows[0].all() and s.rows[1, 2] and not s.rows[1, :2].any()
    np.testing.assert_array_equal(s.r[0, :2], 0.0)  # coincident robots: zero rows
    np.testing.assert_array_equal(s.r[:, 2], 0.0)  # on the ball: zero row
    v = t.velocity(p, None)
    np.testing.assert_array_equal(v, 0.0)
    w = np.ones((2, 3, 2))
    np.testing.assert_array_equal(t.null_project(p, w), w)  # identity projectors


def _bottom_up_b(tasks, p, alive, v0):
    """The NSB recursion v = v_i + N_i v_lower with the braking gate, batched."""
    v = v0
    for t in reversed(tasks):
        s = t._prepare_b(p, alive, {})
        sd = None
        if t.gated:
            s, sd = t._gate_b(s, sd, v)
        v = t._velocity_b(s, sd, None)[0] + t._null_b(s, v)
    return v


def _bottom_up(tasks, p, v0):
    v = v0
    for t in reversed(tasks):
        s = t._prepare(p)
        sd = None
        if t.gated:
            s, sd = t._gate(s, sd, v)
        v = t._velocity(s, sd, None)[0] + t._null(s, v)
    return v


@PROPS
@given(seed=SEEDS, B=st.integers(1, 6), n=st.integers(1, 9))
def test_batched_priority_stack_bottom_up(seed, B, n):
    """Ranks 0, 1, 2 stacked above a goal velocity, as compose composes them."""
    rng = np.random.default_rng(seed)
    p, alive, pts, seg, pv = _scene(rng, B, n)
    kw = _task_kwargs(rng)
    batch, singles = [], []
    for rank in range(3):
        kwr = dict(kw, rank=rank)
        batch.append(_batch_task(kwr, pts, seg, pv))
        singles.append(_singles(kwr, B, pts, seg, pv))
    v0 = rng.normal(0.0, 0.3, (B, n, 2))
    v0[~alive] = 0.0
    v = _bottom_up_b(batch, p, alive, v0)
    for b in range(B):
        idx = np.flatnonzero(alive[b])
        np.testing.assert_array_equal(v[b, ~alive[b]], 0.0)
        if idx.size:
            _close(v[b, idx], _bottom_up([ts[b] for ts in singles], p[b, idx], v0[b, idx]))


@PROPS
@given(seed=SEEDS, B=st.integers(1, 6), n=st.integers(1, 9))
def test_batched_compositions(seed, B, n):
    """compose, layered and motor_schema of obstacle levels above a barycenter, batched."""
    rng = np.random.default_rng(seed)
    p, alive, pts, seg, pv = _scene(rng, B, n)
    kw = _task_kwargs(rng)
    batch = [_batch_task(dict(kw, rank=r), pts, seg, pv) for r in range(2)]
    singles = [_singles(dict(kw, rank=r), B, pts, seg, pv) for r in range(2)]
    bar, goal = Barycenter(gain=0.7), rng.uniform(0.0, 1.2, 2)
    for f in (compose, layered, motor_schema):
        v = f(p, [(batch[0], None), (batch[1], None), (bar, goal)], alive=alive)
        assert v.shape == (B, n, 2) and np.isfinite(v).all()
        for b in range(B):
            idx = np.flatnonzero(alive[b])
            if idx.size:
                stack = [(singles[0][b], None), (singles[1][b], None), (bar, goal)]
                _close(v[b, idx], f(p[b, idx], stack))


def test_set_obstacles_forms():
    t = ObstacleAvoidance(safe_distance=0.2)
    t.set_obstacles(points=np.zeros((3, 1, 2)), segments=np.zeros((3, 2, 2, 2)))
    assert t.points.shape == (3, 1, 2) and t.segments.shape == (3, 2, 2, 2)
    t.set_obstacles(points=np.zeros((3, 1, 2)), segments=np.zeros((2, 2, 2)))  # shared segments
    t.set_obstacles(points=np.zeros((4, 0, 2)))  # empty per-env sets are shared empty sets
    assert t.points.shape == (0, 2)
    t.velocity(np.zeros((2, 1, 2)), None)
    t.set_obstacles(points=[[0.0, 0.0]], segments=[[0.0, 0.0], [1.0, 0.0]])  # the single forms
    assert t.points.shape == (1, 2) and t.segments.shape == (1, 2, 2)
    assert "points=1" in repr(t)


def test_bad_input():
    t = ObstacleAvoidance(safe_distance=0.2)
    t.set_obstacles(points=np.zeros((3, 1, 2)))
    p1 = np.zeros((2, 2))
    with pytest.raises(InvalidInput, match="per-env obstacles for B = 3"):
        t.velocity(p1, None)  # a single configuration with per-env obstacles
    for call in (t.value, t.jacobian, t.closest, t.active, t.full_jacobian):
        with pytest.raises(InvalidInput, match="single configuration"):
            call(p1)
    with pytest.raises(InvalidInput, match="B = 2 envs, but the task holds per-env obstacles"):
        t.velocity(np.zeros((2, 2, 2)), None)
    t.velocity(np.zeros((3, 2, 2)), None)
    with pytest.raises(InvalidInput, match="point_velocities: expected shape"):
        t.set_obstacles(points=np.zeros((3, 1, 2)), point_velocities=np.zeros((1, 2)))
    with pytest.raises(InvalidInput, match="different numbers of envs"):
        t.set_obstacles(points=np.zeros((3, 1, 2)), segments=np.zeros((2, 1, 2, 2)))
    with pytest.raises(InvalidInput, match="points: contains NaN"):
        t.set_obstacles(points=np.full((3, 1, 2), np.nan))
    with pytest.raises(InvalidInput, match="segments: contains NaN"):
        t.set_obstacles(segments=np.full((3, 1, 2, 2), np.nan))
    with pytest.raises(InvalidInput, match=r"points: expected \(k, 2\) points shared"):
        t.set_obstacles(points=np.zeros((3, 1, 3)))
    with pytest.raises(InvalidInput, match="segments: expected"):
        t.set_obstacles(segments=np.zeros((3, 1, 2, 3)))
    t = ObstacleAvoidance(safe_distance=0.2)
    pb, alive = np.zeros((2, 3, 2)), np.ones((2, 3), bool)
    with pytest.raises(InvalidInput, match="p: contains NaN"):
        t.velocity(np.full((2, 3, 2), np.nan), None)
    with pytest.raises(InvalidInput, match="p: expected a"):
        t.velocity(np.zeros((2, 3, 3)), None)
    with pytest.raises(InvalidInput, match="alive: expected a bool array of shape"):
        t.velocity(pb, None, alive=np.ones((2, 2), bool))
    with pytest.raises(InvalidInput, match="alive"):
        t.velocity(pb, None, alive=np.ones((2, 3)))
    with pytest.raises(InvalidInput, match="sigma_d: expected shape"):
        t.velocity(pb, np.zeros(4), alive=alive)
    with pytest.raises(InvalidInput, match="sigma_d: contains NaN"):
        t.velocity(pb, np.full((2, 3), np.nan), alive=alive)
    with pytest.raises(InvalidInput, match="sigma_d_dot: expected shape"):
        t.velocity(pb, None, np.zeros((3, 3)), alive=alive)
    with pytest.raises(InvalidInput, match=r"v: expected shape \(2, 3, 2\)"):
        t.null_project(pb, np.zeros((2, 4, 2)), alive=alive)
    with pytest.raises(InvalidInput, match="v_lower: expected shape"):
        t._gate_b(t._prepare_b(pb, alive, {}), None, np.zeros((2, 2, 2)))
    tm = ObstacleAvoidance(safe_distance=0.2, gain=np.eye(3))
    with pytest.raises(InvalidInput, match="only a scalar gain on a batch"):
        tm.velocity(pb, None, alive=alive)
    with pytest.raises(InvalidInput, match="rank: expected an integer"):
        closest_obstacles_batch(pb, alive, rank=-1)
    with pytest.raises(InvalidInput, match="per-env obstacles for B = 3 envs, but the batch"):
        closest_obstacles_batch(pb, alive, points=np.zeros((3, 1, 2)))
    with pytest.raises(TaskDefinitionError):
        ObstacleAvoidance(safe_distance=-1.0)


def test_levels_of_one_stack_share_search_tables_only_when_they_search_the_same():
    """The ranks > 0 of one compose share a sorted candidate table; a level holding other
    obstacles (or other ranges) must not read another level's table."""
    from nsb_gym.controllers import compose

    rng = np.random.default_rng(3)
    B, n = 4, 6
    p = rng.uniform(0, 1, (B, n, 2))
    alive = rng.random((B, n)) > 0.2
    balls = rng.uniform(0, 1, (B, 1, 2))
    other = rng.uniform(0, 1, (B, 1, 2))
    tasks = [ObstacleAvoidance(points=balls, safe_distance=0.3, rank=1),
             ObstacleAvoidance(points=other, safe_distance=0.3, rank=2),
             ObstacleAvoidance(points=balls, safe_distance=0.3, activation_range=0.5, rank=2)]
    from nsb_gym.controllers import Barycenter

    stack = [(t, None) for t in tasks] + [(Barycenter(), [0.5, 0.5])]
    v = compose(p, stack, alive=alive)
    for b in range(B):
        a = alive[b]
        if not a.any():
            continue
        single = [(ObstacleAvoidance(points=pts[b], safe_distance=0.3, rank=t.rank,
                                     activation_range=t.activation_range), None)
                  for t, pts in zip(tasks, (balls, other, balls))] + [(Barycenter(), [0.5, 0.5])]
        np.testing.assert_allclose(v[b][a], compose(p[b][a], single), rtol=0, atol=1e-12)


def test_rows_switched_off_by_the_gate_have_value_zero():
    """A braking row the gate drops does not exist: its value and error are 0, as a missing
    slot's (the single path drops the row)."""
    p = np.array([[[0.0, 0.0], [0.25, 0.0], [3.0, 3.0]]])
    task = ObstacleAvoidance(safe_distance=0.16, activation_range=0.3, braking=True)
    s = task._prepare_b(p, np.ones((1, 3), bool), {})
    away = np.array([[[-0.1, 0.0], [0.1, 0.0], [0.0, 0.0]]])  # the pair separates: gate drops
    g, _ = task._gate_b(s, None, away)
    assert not g.rows.any() and s.rows[0, :2].all()
    np.testing.assert_array_equal(task._value_b(g), 0.0)
