"""Task functions of the NSB core (thesis 4.1): Jacobians, specifics, degenerate and bad inputs."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import PROPS, fd_jacobian, feature_distances, polygon_positions
from hypothesis import given
from hypothesis import strategies as st

from nsb_gym.controllers import (
    AxisVariance,
    Barycenter,
    Circle,
    InvalidGain,
    InvalidInput,
    MoveToGoal,
    NSBError,
    ObstacleAvoidance,
    Perimeter,
    RigidFormation,
    TaskDefinitionError,
    Variance,
    closest_obstacles,
)
from nsb_gym.controllers.obstacle import KIND_NONE, KIND_POINT, KIND_ROBOT, KIND_SEGMENT

SEEDS = st.integers(0, 2**32 - 1)
SCALES = st.floats(0.1, 10.0)
NS = st.integers(1, 50)

SMOOTH_TASKS = ["Barycenter", "Variance", "AxisVariance", "RigidFormation", "Circle", "Perimeter",
                "MoveToGoal"]


def make_task(kind, rng, scale):
    if kind == "Circle":
        return Circle(center=rng.uniform(-scale, scale, 2))
    if kind == "Perimeter":
        return Perimeter(target=rng.uniform(-scale, scale, 2))
    return {"Barycenter": Barycenter, "Variance": Variance, "AxisVariance": AxisVariance,
            "RigidFormation": RigidFormation, "MoveToGoal": MoveToGoal}[kind]()


# ------------------------------------------------------------------------------------------------
# 1. Jacobians against central finite differences
# ------------------------------------------------------------------------------------------------
@PROPS
@given(kind=st.sampled_from(SMOOTH_TASKS), seed=SEEDS, n=NS, scale=SCALES)
def test_jacobian_matches_finite_differences(kind, seed, n, scale):
    rng = np.random.default_rng(seed)
    task = make_task(kind, rng, scale)
    if kind == "Perimeter":
        # well-separated angles around the target, robots away from it: the order k is stable
        p = polygon_positions(rng, n, scale, target=task.target)
    else:
        p = rng.uniform(-scale, scale, (n, 2))
    J = task.jacobian(p)
    m = task.value(p).shape[0]
    assert J.shape == (m, 2 * n)
    Jfd = fd_jacobian(task.value, p, h=1e-6 * scale)
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-6)


@PROPS
@given(seed=SEEDS, n=NS, scale=SCALES)
def test_values_match_thesis_definitions(seed, n, scale):
    # FD only ties J to value(); this ties value() to the definitions of 4.1 and 3.4.2
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (n, 2))
    c = rng.uniform(-scale, scale, 2)
    pbar = np.array([p[:, 0].sum() / n, p[:, 1].sum() / n])
    dev = p - pbar
    tight = dict(rtol=1e-12, atol=1e-12 * scale**2)
    np.testing.assert_allclose(Barycenter().value(p), pbar, **tight)                  # (4.1.1)
    np.testing.assert_allclose(Variance().value(p),
                               [sum(float(d @ d) for d in dev) / n], **tight)          # (4.4)
    np.testing.assert_allclose(AxisVariance().value(p),
                               [np.mean(dev[:, 0] ** 2), np.mean(dev[:, 1] ** 2)], **tight)  # (4.7)
    np.testing.assert_allclose(RigidFormation().value(p), dev.reshape(-1), **tight)  # (4.11)
    np.testing.assert_allclose(Circle(center=c).value(p),
                               [0.5 * float((q - c) @ (q - c)) for q in p], **tight)  # (4.14)
    np.testing.assert_allclose(MoveToGoal().value(p), p.reshape(-1), atol=0)
    for task in (Barycenter(), Variance(), AxisVariance(), RigidFormation(), Circle(center=c),
                 MoveToGoal(), Perimeter(target=c)):
        sd = task.value(p) + 1.0
        np.testing.assert_allclose(task.error(p, sd), 1.0, rtol=1e-9)


def test_variance_jacobian_uses_exact_factor_not_thesis_erratum():
    # (4.5) prints 2(n-1)/n^2; the exact derivative is 2/n (MISSIONS.md erratum)
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    n = 3
    d = p - p.mean(axis=0)
    np.testing.assert_allclose(Variance().jacobian(p), (2.0 / n) * d.reshape(1, -1), atol=1e-15)
    thesis = (2.0 * (n - 1) / n**2) * d.reshape(1, -1)
    assert not np.allclose(fd_jacobian(Variance().value, p), thesis, atol=1e-3)


def _obstacle_config(rng, n, scale, avoid_robots):
    """Random vehicles + static points/segments with every finite-difference hazard excluded:
    ties between the closest and second-closest feature, distances near the activation boundary
    or near 0, closest points near segment end points."""
    tol = 1e-4 * scale
    for _ in range(500):
        p = rng.uniform(-scale, scale, (n, 2))
        k_pts = int(rng.integers(0, 5))
        k_seg = int(rng.integers(0, 4))
        if k_pts + k_seg == 0 and not (avoid_robots and n >= 2):
            k_pts = 1
        pts = rng.uniform(-scale, scale, (k_pts, 2))
        segs = rng.uniform(-scale, scale, (k_seg, 2, 2))
        D, T = feature_distances(p, pts, segs, avoid_robots)
        if D.shape[1] == 0:
            continue
        Ds = np.sort(D, axis=1)
        dmin = Ds[:, 0]
        if not np.isfinite(dmin).all() or (dmin < 1e-2 * scale).any():
            continue
        if D.shape[1] > 1 and (Ds[:, 1] - Ds[:, 0] < tol).any():
            continue
        j = D.argmin(axis=1) - k_pts
        on_seg = (j >= 0) & (j < k_seg)
        if on_seg.any():
            t = T[on_seg, j[on_seg]]
            if (np.abs(t) < 1e-3).any() or (np.abs(t - 1) < 1e-3).any():
                continue
        srt = np.sort(dmin)
        cands = [0.5 * (a + b) for a, b in zip(srt[:-1], srt[1:], strict=True) if b - a > 4 * tol]
        cands.append(srt[-1] + 0.5 * scale)  # all active
        R = float(cands[int(rng.integers(len(cands)))])
        d = float(rng.uniform(0.2, 1.0) * R)
        return p, pts, segs, R, d
    raise AssertionError("no admissible configuration found")  # pragma: no cover


@PROPS
@given(seed=SEEDS, n=NS, scale=SCALES)
def test_obstacle_jacobian_static_obstacles_matches_fd(seed, n, scale):
    rng = np.random.default_rng(seed)
    p, pts, segs, R, d = _obstacle_config(rng, n, scale, avoid_robots=False)
    task = ObstacleAvoidance(pts, segs, safe_distance=d, activation_range=R, avoid_robots=False)
    J = task.jacobian(p)
    assert J.shape == (task.active(p).size, 2 * n) and J.shape[0] >= 1
    Jfd = fd_jacobian(task.value, p, h=1e-6 * scale)
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-6)
    # without robot obstacles the full and the owned Jacobian coincide
    np.testing.assert_array_equal(task.full_jacobian(p), J)


@PROPS
@given(seed=SEEDS, n=st.integers(2, 50), scale=SCALES)
def test_obstacle_full_and_owned_jacobian_with_robots(seed, n, scale):
    rng = np.random.default_rng(seed)
    p, pts, segs, R, d = _obstacle_config(rng, n, scale, avoid_robots=True)
    task = ObstacleAvoidance(pts, segs, safe_distance=d, activation_range=R, avoid_robots=True)
    h = 1e-6 * scale
    Jfull = task.full_jacobian(p)
    np.testing.assert_allclose(Jfull, fd_jacobian(task.value, p, h=h), rtol=1e-6, atol=1e-6)

    J = task.jacobian(p)
    active = task.active(p)
    assert J.shape == Jfull.shape == (active.size, 2 * n)
    for row, i in enumerate(active):
        own = np.zeros((1, 2))
        for c in range(2):
            dp = np.zeros((n, 2))
            dp[i, c] = h
            own[0, c] = (task.value(p + dp)[row] - task.value(p - dp)[row]) / (2 * h)
        np.testing.assert_allclose(J[row, 2 * i:2 * i + 2], own[0], rtol=1e-6, atol=1e-6)
        rest = np.delete(J[row], [2 * i, 2 * i + 1])
        assert np.all(rest == 0)
    # the cross terms exist exactly where the obstacle is another robot
    kinds = task.closest(p).kind[active]
    diff = np.abs(Jfull - J).sum(axis=1) > 0
    np.testing.assert_array_equal(diff, kinds == KIND_ROBOT)


# ------------------------------------------------------------------------------------------------
# 10. Perimeter
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 5, 6, 12, 40])
def test_perimeter_regular_polygon(n):
    rng = np.random.default_rng(n)
    r = float(rng.uniform(0.1, 3.0))
    c = rng.uniform(-2, 2, 2)
    ang = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
    p = c + r * np.c_[np.cos(ang), np.sin(ang)]
    task = Perimeter(target=c)
    expected = n * 2 * r * np.sin(np.pi / n)
    np.testing.assert_allclose(task.value(p), [expected], rtol=1e-12)
    # (4.22)-(4.23): the radius of escape window l gives sigma = n l
    window = 0.40
    r_l = window / (2 * np.sin(np.pi / n))
    p_l = c + r_l * np.c_[np.cos(ang), np.sin(ang)]
    np.testing.assert_allclose(task.value(p_l), Perimeter.sigma_d_for_window(window, n), rtol=1e-12)
    np.testing.assert_allclose(task.error(p_l, Perimeter.sigma_d_for_window(window, n)), [0.0],
                               atol=1e-12)
    # the regular polygon maximises the perimeter on its circle: the gradient is radial only,
    # i.e. no tangential component for any robot
    row = task.jacobian(p).reshape(n, 2)
    tangent = np.c_[-np.sin(ang), np.cos(ang)]
    np.testing.assert_allclose(np.einsum("ij,ij->i", row, tangent), 0.0, atol=1e-12)


def _perimeter_brute(p, target):
    ang = np.arctan2(p[:, 1] - target[1], p[:, 0] - target[0])
    q = p[np.argsort(ang)]
    return np.linalg.norm(q - np.roll(q, 1, axis=0), axis=1).sum()


@PROPS
@given(seed=SEEDS, n=st.integers(1, 30), scale=SCALES)
def test_perimeter_value_is_angle_ordered_and_permutation_invariant(seed, n, scale):
    rng = np.random.default_rng(seed)
    target = rng.uniform(-scale, scale, 2)
    task = Perimeter(target=target)
    p = rng.uniform(-scale, scale, (n, 2))
    val = task.value(p)
    np.testing.assert_allclose(val, [_perimeter_brute(p, target)], rtol=1e-12)
    perm = rng.permutation(n)
    np.testing.assert_allclose(task.value(p[perm]), val, rtol=1e-12)
    # the Jacobian is permutation-equivariant: robot perm[i]'s row moves with it
    np.testing.assert_allclose(task.jacobian(p[perm]).reshape(n, 2),
                               task.jacobian(p).reshape(n, 2)[perm], atol=1e-12)


def test_perimeter_two_robots():
    p = np.array([[1.0, 0.0], [-0.5, 0.0]])
    task = Perimeter(target=(0.0, 0.0))
    np.testing.assert_allclose(task.value(p), [3.0])  # the same side twice
    np.testing.assert_allclose(task.jacobian(p), [[2.0, 0.0, -2.0, 0.0]])
    np.testing.assert_allclose(task.jacobian(p), fd_jacobian(task.value, p), atol=1e-8)
    v = task.velocity(p, 4.0)  # lengthen: the robots move apart along their line
    assert v[0, 0] > 0 and v[1, 0] < 0 and np.allclose(v[:, 1], 0)


def test_circle_sigma_d_for_radius():
    sd = Circle.sigma_d_for_radius(0.4, 6)
    np.testing.assert_allclose(sd, np.full(6, 0.08))
    ang = 2 * np.pi * np.arange(6) / 6
    p = np.array([1.0, 2.0]) + 0.4 * np.c_[np.cos(ang), np.sin(ang)]
    np.testing.assert_allclose(Circle(center=(1.0, 2.0)).error(p, sd), 0.0, atol=1e-14)


# ------------------------------------------------------------------------------------------------
# 9. Obstacle avoidance specifics
# ------------------------------------------------------------------------------------------------
def test_obstacle_activation_is_absolute_and_strict():
    task = ObstacleAvoidance(points=[[0.0, 0.0]], safe_distance=0.125, activation_range=0.25,
                             avoid_robots=False)
    # 0.0625 (inside d), 0.1875 (between d and R), 0.25 (on R: inactive),
    # 0.3 (< d + R but > R: inactive, the range is absolute, not a margin over d)
    p = np.array([[0.0625, 0.0], [0.0, 0.1875], [-0.25, 0.0], [0.0, -0.3]])
    np.testing.assert_array_equal(task.active(p), [0, 1])
    np.testing.assert_array_equal(task.value(p), [0.0625, 0.1875])
    # default activation range: push-out only
    t2 = ObstacleAvoidance(points=[[0.0, 0.0]], safe_distance=0.125, avoid_robots=False)
    np.testing.assert_array_equal(t2.active(p), [0])
    # the same strict bound for robot obstacles (dense and k-d tree paths)
    robots = ObstacleAvoidance(safe_distance=0.125, activation_range=0.25, avoid_robots=True)
    q = np.array([[0.0, 0.0], [0.25, 0.0], [5.0, 0.0], [5.0, 0.1875]])
    np.testing.assert_array_equal(robots.active(q), [2, 3])
    far = 10.0 * np.c_[np.arange(100), np.ones(100)]  # 100 more robots, 10 m apart
    np.testing.assert_array_equal(robots.active(np.vstack([q, far])), [2, 3])


def test_obstacle_rows_in_vehicle_order():
    pts = [[0.0, 0.0], [5.0, 0.0]]
    task = ObstacleAvoidance(points=pts, safe_distance=0.2, activation_range=0.5,
                             avoid_robots=False)
    p = np.array([[5.3, 0.0], [2.0, 2.0], [0.0, 0.1], [4.6, 0.0], [9.0, 9.0]])
    np.testing.assert_array_equal(task.active(p), [0, 2, 3])
    np.testing.assert_allclose(task.value(p), [0.3, 0.1, 0.4])
    J = task.jacobian(p)
    expected = np.zeros((3, 10))
    expected[0, 0] = 1.0   # vehicle 0, r = +x
    expected[1, 5] = 1.0   # vehicle 2, r = +y
    expected[2, 6] = -1.0  # vehicle 3, r = -x
    np.testing.assert_allclose(J, expected)


def test_obstacle_no_active_rows():
    task = ObstacleAvoidance(points=[[10.0, 10.0]], safe_distance=0.2, activation_range=0.5)
    p = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert task.value(p).shape == (0,)
    assert task.jacobian(p).shape == (0, 6)
    assert task.full_jacobian(p).shape == (0, 6)
    np.testing.assert_array_equal(task.velocity(p, None), np.zeros((3, 2)))
    v = np.random.default_rng(0).normal(size=(3, 2))
    np.testing.assert_array_equal(task.null_project(p, v), v)
    assert task.error(p, None).shape == (0,)


def test_obstacle_velocity_formula_pulls_in_and_pushes_out():
    d, R, lam = 0.1, 0.3, 0.5
    task = ObstacleAvoidance(points=[[1.0, 1.0]], safe_distance=d, activation_range=R,
                             avoid_robots=False, gain=lam)
    u = np.array([0.6, 0.8])
    p = np.array([1.0, 1.0]) + np.array([0.2 * u, 0.05 * -u])  # 0.2 (between d and R), 0.05
    v = task.velocity(p, None)
    r = np.array([u, -u])
    np.testing.assert_allclose(v, lam * (d - np.array([0.2, 0.05]))[:, None] * r, atol=1e-15)
    assert v[0] @ r[0] < 0  # between d and R: pulled in toward d
    assert v[1] @ r[1] > 0  # inside d: pushed out
    # sigma_d None is the safe distance
    np.testing.assert_array_equal(task.velocity(p, None), task.velocity(p, d))
    np.testing.assert_array_equal(task.error(p, None), task.error(p, [d, d]))
    # a different sigma_d changes the answer
    assert not np.allclose(task.velocity(p, 2 * d), v)
    # null space: tangent only
    w = np.array([[1.0, 0.0], [0.0, 1.0]])
    Nw = task.null_project(p, w)
    np.testing.assert_allclose(np.einsum("ij,ij->i", Nw, r), 0.0, atol=1e-15)
    np.testing.assert_allclose(Nw, w - r * np.einsum("ij,ij->i", r, w)[:, None], atol=1e-15)


def test_obstacle_closest_among_points_segments_robots():
    pts = [[0.0, 0.0]]
    segs = [[[10.0, -1.0], [10.0, 1.0]]]
    task = ObstacleAvoidance(points=pts, segments=segs, safe_distance=0.5, activation_range=2.0,
                             avoid_robots=True)
    p = np.array([
        [0.3, 0.0],     # point at 0.3 (robot 1 is 0.5 away)
        [0.8, 0.0],     # robot 0 at 0.5 vs point at 0.8
        [9.6, 0.2],     # segment at 0.4
        [20.0, 20.0],   # far from all: closest is the segment end point, inactive
        [9.0, 5.0],     # segment end point (10, 1) at sqrt(17) > R: inactive
    ])
    c = task.closest(p)
    np.testing.assert_array_equal(c.kind, [KIND_POINT, KIND_ROBOT, KIND_SEGMENT, KIND_SEGMENT,
                                           KIND_SEGMENT])
    np.testing.assert_array_equal(c.index, [0, 0, 0, 0, 0])
    np.testing.assert_allclose(c.point, [[0.0, 0.0], [0.3, 0.0], [10.0, 0.2], [10.0, 1.0],
                                         [10.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(c.dist, [0.3, 0.5, 0.4, np.hypot(10, 19), np.sqrt(17)])
    np.testing.assert_array_equal(task.active(p), [0, 1, 2])
    np.testing.assert_allclose(task.value(p), [0.3, 0.5, 0.4])
    # the robot obstacle's columns appear only in the full Jacobian
    Jf = task.full_jacobian(p)
    np.testing.assert_allclose(Jf[1, 0:2], [-1.0, 0.0])
    np.testing.assert_allclose(task.jacobian(p)[1, 0:2], [0.0, 0.0])
    # robots ignored with avoid_robots=False: vehicle 1 sees the point at 0.8
    t2 = ObstacleAvoidance(points=pts, segments=segs, safe_distance=0.5, activation_range=2.0,
                           avoid_robots=False)
    np.testing.assert_allclose(t2.value(p), [0.3, 0.8, 0.4])
    # module-level helper agrees
    c2 = closest_obstacles(p, pts, segs, avoid_robots=True, robot_range=2.0)
    np.testing.assert_array_equal(c2.kind, c.kind)


def _brute_nearest_robot(p, upper):
    D = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=2)
    np.fill_diagonal(D, np.inf)
    j = D.argmin(axis=1)
    d = D[np.arange(len(p)), j]
    return np.where(d < upper, d, np.inf), np.where(d < upper, j, -1)


@pytest.mark.parametrize("duplicates", [False, True])
def test_kdtree_path_matches_brute_force(duplicates):
    rng = np.random.default_rng(7)
    n = 200  # > 96: k-d tree path
    p = rng.uniform(0, 4, (n, 2))
    if duplicates:
        p[10] = p[20]
        p[30] = p[31] = p[32]
    R = 0.2
    task = ObstacleAvoidance(safe_distance=0.1, activation_range=R, avoid_robots=True)
    c = task.closest(p)
    d_ref, j_ref = _brute_nearest_robot(p, R)
    np.testing.assert_allclose(c.dist, d_ref, rtol=1e-12)
    ok = np.isfinite(d_ref)
    assert 0 < ok.sum() < n
    assert np.all(c.index[ok] != np.flatnonzero(ok))  # never itself
    # the reported robot is at the reported distance (ties among duplicates may pick either)
    np.testing.assert_allclose(np.linalg.norm(p[ok] - p[c.index[ok]], axis=1), c.dist[ok],
                               atol=1e-12)
    if not duplicates:
        np.testing.assert_array_equal(c.index, j_ref)
    np.testing.assert_array_equal(c.kind, np.where(ok, KIND_ROBOT, KIND_NONE))
    # the dense path (n <= 96) on the first 90 robots agrees with the same reference
    q = p[:90]
    cq = task.closest(q)
    dq, jq = _brute_nearest_robot(q, R)
    np.testing.assert_allclose(cq.dist, dq, rtol=1e-12)
    np.testing.assert_array_equal(cq.index, jq)


# ------------------------------------------------------------------------------------------------
# 6. Degenerate inputs: finite outputs, no warnings
# ------------------------------------------------------------------------------------------------
def _degenerate_cases():
    coincident = np.full((5, 2), 0.3)
    two_at_one = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.5]])
    single = np.array([[0.4, -0.2]])
    flat_y = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]])  # zero variance on y
    return {"coincident": coincident, "two_at_one": two_at_one, "single": single,
            "flat_y": flat_y}


def _degenerate_tasks(p):
    return [
        (Barycenter(), np.array([1.0, 2.0])),
        (Variance(), 0.5),
        (AxisVariance(), np.array([0.2, 0.3])),
        (RigidFormation(), np.arange(2 * len(p), dtype=float)),
        (Circle(center=p[0]), 0.08),          # robot 0 exactly at the centre
        (Perimeter(target=p[0]), 1.0),        # robot 0 exactly at the target
        (MoveToGoal(), np.zeros(2 * len(p))),
        (ObstacleAvoidance(points=[p[0]], safe_distance=0.2, activation_range=0.5), None),
        (ObstacleAvoidance(points=[p[0]], segments=[[p[0], p[0]]], safe_distance=0.2,
                           avoid_robots=False), 0.1),  # degenerate zero-length segment
    ]


@pytest.mark.parametrize("case", list(_degenerate_cases()))
def test_degenerate_inputs_are_finite(case):
    p = _degenerate_cases()[case]
    n = p.shape[0]
    v = np.random.default_rng(1).normal(size=(n, 2))
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        for task, sd in _degenerate_tasks(p):
            val = task.value(p)
            J = task.jacobian(p)
            vel = task.velocity(p, sd)
            Nv = task.null_project(p, v)
            for a in (val, J, vel, Nv):
                assert np.isfinite(a).all(), (case, task)
            assert vel.shape == Nv.shape == (n, 2)
            assert J.shape == (val.shape[0], 2 * n)


def test_zero_rows_give_zero_velocity_and_identity_projection():
    rng = np.random.default_rng(2)
    coincident = np.full((4, 2), -1.0)
    w = rng.normal(size=(4, 2))
    with np.errstate(all="raise"):
        for task, sd in [(Variance(), 1.0), (AxisVariance(), [1.0, 1.0])]:
            np.testing.assert_array_equal(task.velocity(coincident, sd), np.zeros((4, 2)))
            np.testing.assert_array_equal(task.null_project(coincident, w), w)
        # zero spread on y only: the x row still acts, the y row is released
        flat = np.array([[0.0, 1.0], [1.0, 1.0], [3.0, 1.0]])
        vel = AxisVariance().velocity(flat, [2.0, 1.0])
        assert np.all(vel[:, 1] == 0) and np.abs(vel[:, 0]).max() > 0
        # a robot at the circle centre: zero velocity, its velocity passes unprojected
        p = np.array([[0.0, 0.0], [1.0, 0.0]])
        circ = Circle(center=(0.0, 0.0))
        vc = circ.velocity(p, 2.0)
        np.testing.assert_array_equal(vc[0], [0.0, 0.0])
        np.testing.assert_allclose(vc[1], [1.5, 0.0])
        np.testing.assert_allclose(circ.null_project(p, w[:2])[0], w[0])
        # a robot on its point obstacle: zero row, zero velocity, identity projection
        obs = ObstacleAvoidance(points=[[1.0, 0.0]], safe_distance=0.3, avoid_robots=False)
        np.testing.assert_array_equal(obs.velocity(p, None)[1], [0.0, 0.0])
        np.testing.assert_array_equal(obs.null_project(p, w[:2]), w[:2])
        np.testing.assert_array_equal(obs.value(p), [0.0])


def test_damped_inverse_is_bounded_below_eps():
    # near-zero spread: the damped pseudo-inverse stays bounded by |x| / eps (variable damping)
    rng = np.random.default_rng(3)
    task = Variance()
    for s in [1e-9, 1e-6, 1e-4, 5e-3, 9.9e-3]:
        p = rng.normal(size=(6, 2))
        p = p - p.mean(axis=0)
        J = task.jacobian(p)
        p *= s / np.linalg.norm(J)  # row norm |J_v| = s < eps = 1e-2
        x = 1.0
        v = task.velocity(p, task.value(p)[0] + x)  # gain 1: x = sigma_d - sigma
        assert np.linalg.norm(v) <= x / task.damping_eps * (1 + 1e-9)
        exact = np.linalg.pinv(task.jacobian(p)) @ [x]
        assert np.linalg.norm(v.reshape(-1)) < np.linalg.norm(exact)
        # the variable damping of the module docstring: lambda^2 = lmax^2 (1 - (s / eps)^2)
        lam2 = task.damping_max**2 * (1 - (s / task.damping_eps) ** 2)
        np.testing.assert_allclose(np.linalg.norm(v), s * x / (s**2 + lam2), rtol=1e-6)
    # ... which is continuous at s = eps: just below it the result is almost the exact one
    p = rng.normal(size=(6, 2))
    p *= (1 - 1e-4) * task.damping_eps / np.linalg.norm(task.jacobian(p))
    v = task.velocity(p, task.value(p)[0] + 1.0)
    exact = np.linalg.pinv(task.jacobian(p)) @ [1.0]
    np.testing.assert_allclose(v.reshape(-1), exact, rtol=1e-3)


# ------------------------------------------------------------------------------------------------
# 7. Bad input
# ------------------------------------------------------------------------------------------------
ALL_TASKS = [Barycenter, Variance, AxisVariance, RigidFormation, Circle, Perimeter, MoveToGoal,
             ObstacleAvoidance]


@pytest.mark.parametrize("cls", ALL_TASKS)
@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((3, 3)), np.zeros((0, 2)), [],
                                 [[0.0, np.nan], [1.0, 1.0]], [[np.inf, 0.0]]],
                         ids=["shape3", "shape3x3", "empty", "emptylist", "nan", "inf"])
def test_bad_positions(cls, bad):
    task = cls()
    for call in (task.value, task.jacobian,
                 lambda q: task.velocity(q, 0.0),
                 lambda q: task.null_project(q, np.zeros((2, 2)))):
        with pytest.raises(InvalidInput, match="p:"):
            call(bad)
    with pytest.raises(ValueError, match="p:"):
        task.value(bad)


P3 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


@pytest.mark.parametrize("task,bad", [
    (Barycenter(), [1.0, 2.0, 3.0]),
    (Barycenter(), 1.0),
    (AxisVariance(), [1.0]),
    (RigidFormation(), np.zeros(5)),
    (Circle(), np.zeros(2)),
    (MoveToGoal(), np.zeros(2)),
    (Variance(), [1.0, 2.0]),
    (Perimeter(), [1.0, 1.0]),
    (ObstacleAvoidance(points=[[0.0, 0.0]], safe_distance=0.5, avoid_robots=False),
     [0.1, 0.1]),
])
def test_bad_sigma_d_shape(task, bad):
    with pytest.raises(InvalidInput, match="sigma_d:"):
        task.velocity(P3, bad)
    with pytest.raises(InvalidInput, match="sigma_d:"):
        task.error(P3, bad)


@pytest.mark.parametrize("task,sd", [
    (Barycenter(), [np.nan, 0.0]), (Variance(), np.nan), (Circle(), [0.1, np.inf, 0.1]),
    (ObstacleAvoidance(points=[[0.0, 0.0]], safe_distance=0.5), np.nan),
])
def test_nan_sigma_d(task, sd):
    with pytest.raises(InvalidInput, match="sigma_d:"):
        task.velocity(P3, sd)


def test_bad_sigma_d_dot_and_velocity_shapes():
    with pytest.raises(InvalidInput, match="sigma_d_dot:"):
        Barycenter().velocity(P3, [0.0, 0.0], [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInput, match="sigma_d_dot:"):
        Barycenter().velocity(P3, [0.0, 0.0], [np.nan, 0.0])
    with pytest.raises(InvalidInput, match="v:"):
        Barycenter().null_project(P3, np.zeros((2, 2)))
    with pytest.raises(InvalidInput, match="v:"):
        Variance().null_project(P3, [[np.nan, 0.0]] * 3)


@pytest.mark.parametrize("gain", [
    -1.0, 0.0, np.nan, np.inf,
    np.ones((2, 3)), np.ones(3),
    np.array([[1.0, 0.0], [0.0, -1.0]]),   # not PD
    np.array([[1.0, 2.0], [2.0, 1.0]]),    # symmetric indefinite
    np.array([[1.0, 0.5], [0.0, 1.0]]),    # not symmetric
    np.array([[1.0, np.nan], [np.nan, 1.0]]),
])
def test_bad_gain(gain):
    with pytest.raises(InvalidGain, match="gain:"):
        Barycenter(gain=gain)
    task = Barycenter()
    with pytest.raises(InvalidGain, match="gain:"):
        task.gain = gain
    assert task.gain == 1.0  # unchanged after a rejected set


def test_matrix_gain_dimension_mismatch():
    with pytest.raises(InvalidInput, match="gain:"):
        Barycenter(gain=np.eye(3)).velocity(P3, [0.0, 0.0])
    # a good matrix gain works and is copied on set
    G = np.diag([1.0, 2.0])
    t = Barycenter(gain=G)
    G[0, 0] = -5.0
    np.testing.assert_allclose(t.velocity(P3, [1.0 / 3 + 1, 1.0 / 3 + 1]),
                               np.tile([1.0, 2.0], (3, 1)))


@pytest.mark.parametrize("make,match", [
    (lambda: ObstacleAvoidance(safe_distance=-0.1), "safe_distance:"),
    (lambda: ObstacleAvoidance(safe_distance=np.nan), "safe_distance:"),
    (lambda: ObstacleAvoidance(safe_distance=0.1, activation_range=0.0), "activation_range:"),
    (lambda: ObstacleAvoidance(safe_distance=0.1, activation_range=np.nan), "activation_range:"),
    (lambda: Circle(center=(0.0, 0.0, 0.0)), "center:"),
    (lambda: Circle(center=(np.nan, 0.0)), "center:"),
    (lambda: Perimeter(target=[1.0]), "target:"),
    (lambda: Variance(damping_eps=0.0), "damping_eps:"),
    (lambda: Variance(damping_max=-1.0), "damping_max:"),
])
def test_bad_task_definition(make, match):
    with pytest.raises(TaskDefinitionError, match=match):
        make()


@pytest.mark.parametrize("make,match", [
    (lambda: ObstacleAvoidance(points=[[0.0, 0.0, 0.0]]), "points:"),
    (lambda: ObstacleAvoidance(points=[[np.nan, 0.0]]), "points:"),
    (lambda: ObstacleAvoidance(segments=[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]), "segments:"),
    (lambda: ObstacleAvoidance(segments=[[[0.0, 0.0], [np.inf, 1.0]]]), "segments:"),
])
def test_bad_obstacles(make, match):
    with pytest.raises(InvalidInput, match=match):
        make()


def test_error_hierarchy():
    for cls in (InvalidGain, InvalidInput, TaskDefinitionError):
        assert issubclass(cls, NSBError) and issubclass(cls, ValueError)
