"""Obstacle avoidance with several obstacles (thesis 4.1.7: closest first) and braking rows."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import fd_jacobian

from nsb_gym.controllers import (
    Barycenter,
    InvalidInput,
    ObstacleAvoidance,
    RigidFormation,
    TaskDefinitionError,
    compose,
    compose_terms,
    layered,
    motor_schema,
)
from nsb_gym.controllers import search as ob


def _scene(rng, n, k_pts=3, k_seg=2):
    p = rng.uniform(0.0, 2.0, (n, 2))
    pts = rng.uniform(0.0, 2.0, (k_pts, 2))
    a = rng.uniform(0.0, 2.0, (k_seg, 2))
    segs = np.stack([a, a + rng.uniform(-0.5, 0.5, (k_seg, 2))], axis=1)
    return p, pts, segs


@pytest.mark.parametrize("n", [1, 2, 7, 40, 130])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rank_zero_search_is_the_closest_search(n, seed):
    rng = np.random.default_rng(seed)
    p, pts, segs = _scene(rng, n)
    for rr, sr in ((np.inf, np.inf), (0.3, 0.5), (0.05, 0.1)):
        a = ob._closest(p, pts, segs, True, rr, sr)
        b = ob._kth_closest(p, pts, segs, True, rr, sr, 0)
        for field in ("dist", "point", "kind", "index"):  # the same arithmetic: bit for bit
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


@pytest.mark.parametrize("n", [3, 9, 120])
@pytest.mark.parametrize("k", [1, 2])
def test_kth_closest_matches_brute_force(n, k):
    rng = np.random.default_rng(n + 10 * k)
    p, pts, segs = _scene(rng, n)
    rr, sr = 0.6, 0.4
    c = ob._kth_closest(p, pts, segs, True, rr, sr, k)
    robot_d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    # brute force over candidates with the same ranges (robots within rr, statics within sr)
    q = ob.segment_closest_points(p, segs)
    for i in range(n):
        cand = sorted([d for d in np.hypot(*(p[i] - pts).T) if d < sr]
                      + [d for d in np.hypot(*(p[i] - q[i]).T) if d < sr]
                      + [robot_d[i, j] for j in range(n) if j != i and robot_d[i, j] < rr])
        want = cand[k] if len(cand) > k else np.inf
        assert c.dist[i] == pytest.approx(want, abs=1e-12)
        if np.isfinite(want):
            # the reported point is at the reported distance
            assert np.hypot(*(p[i] - c.point[i])) == pytest.approx(c.dist[i], abs=1e-12)


def test_second_rank_takes_the_next_obstacle_and_its_jacobian_matches_fd():
    p = np.array([[0.0, 0.0], [0.10, 0.0], [0.0, 0.13], [1.0, 1.0]])
    first = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3)
    second = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3, rank=1)
    assert first.closest(p).index[0] == 1 and second.closest(p).index[0] == 2
    assert second.closest(p).index[3] == -1  # nothing within range
    np.testing.assert_array_equal(second.active(p), [0, 1, 2])
    Jfd = fd_jacobian(second.value, p, h=1e-7)
    np.testing.assert_allclose(second.full_jacobian(p), Jfd, atol=1e-6)
    # NSB with both ranks: robot 0 neither approaches robot 1 nor robot 2 when pushed at both
    goal = Barycenter(gain=5.0)
    v = compose(p, [(first, 0.2), (second, 0.2), (goal, p.mean(0) + [0.5, 0.5])])
    r01, r02 = (p[0] - p[1]) / 0.10, (p[0] - p[2]) / 0.13
    assert v[0] @ r01 > 0 and v[0] @ r02 > 0


def test_braking_rows_hold_their_distance_and_rows_inside_d_push_out():
    p = np.array([[0.0, 0.0], [0.25, 0.0], [2.0, 2.0], [2.1, 2.0]])
    task = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3, braking=True, gain=1.0)
    np.testing.assert_array_equal(task.active(p), [0, 1, 2, 3])
    v = task.velocity(p, None)
    np.testing.assert_allclose(v[:2], 0.0, atol=1e-15)  # 0.25 m: in [d, R), held
    np.testing.assert_allclose(v[2], [-0.1, 0.0])  # 0.10 m: pushed out to d at lambda (d - 0.1)
    np.testing.assert_allclose(v[3], [0.1, 0.0])
    # without braking the 0.25 m pair is pulled in to d (the thesis' rule)
    plain = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3)
    np.testing.assert_allclose(plain.velocity(p, None)[0], [0.05, 0.0])


def test_braking_in_compose_stops_approach_but_lets_the_robot_leave():
    p = np.array([[0.0, 0.0], [0.25, 0.0]])
    task = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3, braking=True)
    free = RigidFormation()
    # formation pulling the pair together: the approach components are removed
    closer = np.array([[-0.05, 0.03], [0.05, -0.03]]).reshape(-1)
    v = compose(p, [(task, None), (free, closer)])
    np.testing.assert_allclose(v[:, 0], 0.0, atol=1e-15)
    # ... and the tangential motion passes untouched
    np.testing.assert_allclose(v[:, 1], free.velocity(p, closer)[:, 1], atol=1e-15)
    assert np.abs(v[:, 1]).min() > 0.01
    # formation pushing them apart: untouched (a held row would have blocked it)
    apart = np.array([[-0.2, 0.05], [0.2, -0.05]]).reshape(-1)
    np.testing.assert_array_equal(compose(p, [(task, None), (free, apart)]),
                                  free.velocity(p, apart))
    terms = compose_terms(p, [(task, None), (free, closer)])
    np.testing.assert_allclose(terms.velocity, v, atol=1e-15)
    np.testing.assert_allclose(sum(t.contribution for t in terms.levels), v, atol=1e-15)


def test_braking_rows_leave_layered_and_motor_schema_only_the_push_out_rows():
    p = np.array([[0.0, 0.0], [0.25, 0.0], [2.0, 2.0], [2.1, 2.0]])
    task = ObstacleAvoidance(safe_distance=0.2, activation_range=0.3, braking=True)
    goal = Barycenter()
    stack = [(task, None), (goal, p.mean(0) + [0.3, 0.0])]
    lay = layered(p, stack)
    np.testing.assert_allclose(lay[:2], goal.velocity(p, p.mean(0) + [0.3, 0.0])[:2])
    np.testing.assert_allclose(lay[2:], task.velocity(p, None)[2:])
    ms = motor_schema(p, stack)
    np.testing.assert_allclose(ms[:2], goal.velocity(p, p.mean(0) + [0.3, 0.0])[:2])


def test_braking_off_is_the_thesis_task_bit_for_bit():
    rng = np.random.default_rng(5)
    p, pts, segs = _scene(rng, 12)
    a = ObstacleAvoidance(pts, segs, safe_distance=0.2, activation_range=0.4)
    b = ObstacleAvoidance(pts, segs, safe_distance=0.2, activation_range=0.4, rank=0, braking=False)
    stack = lambda t: [(t, None), (Barycenter(), np.ones(2))]  # noqa: E731
    np.testing.assert_array_equal(compose(p, stack(a)), compose(p, stack(b)))


@pytest.mark.parametrize("rank", [-1, 1.5, True, "1"])
def test_bad_rank_is_a_clear_error(rank):
    with pytest.raises(TaskDefinitionError, match="rank"):
        ObstacleAvoidance(rank=rank)


def test_moving_point_obstacle_is_fed_forward():
    p = np.array([[0.0, 0.0], [3.0, 3.0]])
    v_ball = np.array([[0.15, 0.0]])  # the ball at x = -0.4 rolls towards robot 0
    task = ObstacleAvoidance(points=[[-0.4, 0.0]], safe_distance=0.3, activation_range=0.5,
                             avoid_robots=False, braking=True)
    task.set_obstacles(points=[[-0.4, 0.0]], point_velocities=v_ball)
    # a held row retreats at the ball's approach speed: the distance stays constant
    np.testing.assert_allclose(task.velocity(p, None)[0], [0.15, 0.0], atol=1e-15)
    # in compose the row acts although the robot itself does not move (the ball approaches)
    v = compose(p, [(task, None), (Barycenter(), p.mean(0))])
    np.testing.assert_allclose(v[0], [0.15, 0.0], atol=1e-15)
    # static again: the held row has zero velocity and, unapproached, drops out of compose
    task.set_obstacles(points=[[-0.4, 0.0]])
    np.testing.assert_allclose(task.velocity(p, None), 0.0, atol=1e-15)
    np.testing.assert_array_equal(compose(p, [(task, None), (Barycenter(), p.mean(0))]),
                                  np.zeros((2, 2)))


def test_point_velocities_must_match_the_points():
    task = ObstacleAvoidance(points=[[0.0, 0.0], [1.0, 1.0]])
    with pytest.raises(InvalidInput, match="point_velocities"):
        task.set_obstacles(points=[[0.0, 0.0], [1.0, 1.0]], point_velocities=[[0.1, 0.0]])
    with pytest.raises(InvalidInput, match="point_velocities|points"):
        task.set_obstacles(points=[[0.0, 0.0]], point_velocities=[[np.nan, 0.0]])


@pytest.mark.parametrize("seed", range(4))
def test_scalar_and_array_kth_searches_agree_bit_for_bit(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    for trial in range(300):
        n = int(rng.integers(1, 9))
        p, pts, segs = _scene(rng, n, int(rng.integers(0, 4)), int(rng.integers(0, 3)))
        if trial % 5 == 0 and n > 1:
            p[1] = p[0]  # coincident robots: ties
        if trial % 7 == 0 and segs.shape[0]:
            segs[0, 1] = segs[0, 0]  # a zero-length segment
        k = int(rng.integers(0, 3))
        rr, sr = ((np.inf, np.inf), (0.3, 0.5))[trial % 2]
        a = ob._kth_closest_scalar(p, pts, segs, True, rr, sr, k)
        with monkeypatch.context() as m:
            m.setattr(ob, "_SCALAR_MAX_ROBOTS", 0)  # force the array search
            b = ob._kth_closest(p, pts, segs, True, rr, sr, k)
        for field in ("dist", "point", "kind", "index"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
