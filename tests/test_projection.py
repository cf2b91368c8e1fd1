"""Augmented-Jacobian null projector (``nsb_gym.controllers.projection``) and the sparse task
Jacobians / null bases it is built from (``Task.sparse_jacobian``, ``Task.null_basis``).

The reference everywhere is dense: ``J_A`` is the vstack of the *exact* Jacobians (``jacobian()``,
``full_jacobian()`` for the obstacle task) and ``N_A v = (I - pinv(J_A) J_A) v``.

Random configurations for the projector live on a 5 cm grid: robots close together (robot-robot
rows, mutual-nearest pairs, 2-robot clusters), coincident robots and a robot exactly on an obstacle
occur often, while no two Jacobian rows are *nearly* (but not exactly) dependent, so the rank
decisions of the library and of the dense reference cannot legitimately differ. Two rank-decision
defects found while writing these tests are kept as regressions (``test_regression_*``).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from conftest import fd_jacobian, feature_distances, polygon_positions
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from scipy import sparse

from nsb_gym.controllers import (
    AxisVariance,
    Barycenter,
    Circle,
    MoveToGoal,
    ObstacleAvoidance,
    Perimeter,
    RigidFormation,
    Variance,
)
from nsb_gym.controllers.obstacle import KIND_ROBOT
from nsb_gym.controllers.projection import augmented_jacobian, augmented_null_project

SEEDS = st.integers(0, 2**32 - 1)
MANY = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
SOME = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

ROW_TASKS = ["Barycenter", "Variance", "AxisVariance", "RigidFormation", "Circle", "Perimeter",
             "MoveToGoal"]
GRID = 0.05  # m
TOL = 1e-9


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def exact_jacobian(task, p):
    """Dense exact Jacobian: full_jacobian() for the obstacle task, jacobian() otherwise."""
    if isinstance(task, ObstacleAvoidance):
        return task.full_jacobian(p)
    return task.jacobian(p)


def stacked(p, tasks):
    n = np.asarray(p).shape[0]
    mats = [exact_jacobian(t, p) for t in tasks]
    return np.vstack(mats) if mats else np.zeros((0, 2 * n))


def dense_project(p, tasks, v, rcond=1e-9):
    """Reference N_A v = (I - pinv(J_A) J_A) v, (n, 2)."""
    n = np.asarray(p).shape[0]
    J = stacked(p, tasks)
    x = np.asarray(v, float).reshape(-1)
    if J.shape[0] == 0:
        return x.reshape(n, 2)
    return (x - np.linalg.pinv(J, rcond=rcond) @ (J @ x)).reshape(n, 2)


def numerical_rank(M, rtol=1e-9):
    if M.shape[0] == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int((s > max(1e-12, rtol * s[0])).sum()) if s.size else 0


def make_task(kind, rng, scale=1.0):
    if kind == "Circle":
        return Circle(center=rng.uniform(-scale, scale, 2))
    if kind == "Perimeter":
        return Perimeter(target=rng.uniform(-scale, scale, 2))
    return {"Barycenter": Barycenter, "Variance": Variance, "AxisVariance": AxisVariance,
            "RigidFormation": RigidFormation, "MoveToGoal": MoveToGoal}[kind]()


def obstacle_scene():
    """Hand-made obstacle configuration, every row kind present, no ties (safe for FD).

    robot 0 and 1: mutual nearest pair (0.10 m); robot 2: nearest robot is 1, whose nearest is 0
    (one-way robot row); robot 3: point obstacle; robot 4: segment obstacle (interior point);
    robot 5: nothing within range (no row); robots 6 and 7: a second mutual pair.
    """
    p = np.array([[0.0, 0.0], [0.1, 0.0], [0.27, 0.06], [1.0, 1.0], [2.0, 0.12], [3.0, 3.0],
                  [0.0, 2.0], [0.13, 2.05]])
    pts = np.array([[1.1, 1.02]])
    segs = np.array([[[1.5, 0.0], [2.5, 0.0]]])
    task = ObstacleAvoidance(points=pts, segments=segs, safe_distance=0.2, activation_range=0.3)
    return p, task


def fd_safe_obstacle(rng, n, scale):
    """Random obstacle configuration with no finite-difference hazard (ties, range boundary,
    zero distance, segment end points); returns (p, task) or None."""
    tol = 1e-4 * scale
    p = rng.uniform(-scale, scale, (n, 2))
    pts = rng.uniform(-scale, scale, (int(rng.integers(0, 4)), 2))
    segs = rng.uniform(-scale, scale, (int(rng.integers(0, 3)), 2, 2))
    D, T = feature_distances(p, pts, segs, avoid_robots=True)
    if D.shape[1] == 0:
        return None
    Ds = np.sort(D, axis=1)
    if not np.isfinite(Ds[:, 0]).all() or (Ds[:, 0] < 1e-2 * scale).any():
        return None
    if D.shape[1] > 1 and (Ds[:, 1] - Ds[:, 0] < tol).any():
        return None
    j = D.argmin(axis=1) - pts.shape[0]
    on_seg = (j >= 0) & (j < segs.shape[0])
    if on_seg.any():
        t = T[on_seg, j[on_seg]]
        if (np.abs(t) < 1e-3).any() or (np.abs(t - 1) < 1e-3).any():
            return None
    srt = np.sort(Ds[:, 0])
    gaps = [0.5 * (a + b) for a, b in zip(srt[:-1], srt[1:], strict=True) if b - a > 4 * tol]
    R = float(rng.choice(gaps + [srt[-1] + 0.5 * scale]))
    task = ObstacleAvoidance(points=pts, segments=segs, safe_distance=0.5 * R, activation_range=R)
    return p, task


# ------------------------------------------------------------------------------------------------
# 1. sparse_jacobian
# ------------------------------------------------------------------------------------------------
@SOME
@given(kind=st.sampled_from(ROW_TASKS), seed=SEEDS, n=st.integers(1, 40),
       exact=st.booleans(), snap=st.booleans())
def test_sparse_jacobian_equals_dense_jacobian(kind, seed, n, exact, snap):
    rng = np.random.default_rng(seed)
    task = make_task(kind, rng)
    p = rng.uniform(-1, 1, (n, 2))
    if snap:  # coincident robots, robots on the circle centre / perimeter target, zero spread
        p = np.round(p / 0.5) * 0.5
    S = task.sparse_jacobian(p, exact=exact)
    assert sparse.issparse(S) and S.format == "csr"
    J = task.jacobian(p)
    assert S.shape == J.shape == (task.value(p).shape[0], 2 * n)
    np.testing.assert_array_equal(S.toarray(), J)


@SOME
@given(seed=SEEDS, n=st.integers(1, 40), spread=st.sampled_from([3, 8, 30]))
def test_obstacle_sparse_jacobian_inexact_and_exact(seed, n, spread):
    rng = np.random.default_rng(seed)
    p = rng.integers(0, spread + 1, (n, 2)) * GRID
    if n >= 3:
        p[1] = p[0]  # coincident robots: zero rows, never NaN
    pts = rng.integers(0, spread + 1, (2, 2)) * GRID
    pts[0] = p[-1]  # a robot exactly on an obstacle
    segs = np.array([[[0.0, 0.5 * spread * GRID], [spread * GRID, 0.5 * spread * GRID]]])
    task = ObstacleAvoidance(points=pts, segments=segs, safe_distance=0.1, activation_range=0.2)
    S0, S1 = task.sparse_jacobian(p, exact=False), task.sparse_jacobian(p, exact=True)
    assert S0.format == "csr" and S1.format == "csr"
    np.testing.assert_array_equal(S0.toarray(), task.jacobian(p))
    np.testing.assert_allclose(S1.toarray(), task.full_jacobian(p), rtol=0, atol=1e-15)
    assert np.isfinite(S1.toarray()).all()
    c = task.closest(p)
    robot_rows = c.kind[task.active(p)] == KIND_ROBOT
    event(f"robot rows: {bool(robot_rows.any())}")


def test_obstacle_sparse_jacobian_kd_tree_path():
    # above 96 robots the neighbours come from a k-d tree; clustered robots, some coincident
    rng = np.random.default_rng(7)
    p = rng.integers(0, 40, (150, 2)) * 0.02
    p[10] = p[11]
    task = ObstacleAvoidance(points=[[0.4, 0.4]], safe_distance=0.05, activation_range=0.06)
    S = task.sparse_jacobian(p, exact=True)
    F = task.full_jacobian(p)
    assert (task.closest(p).kind[task.active(p)] == KIND_ROBOT).sum() > 50
    np.testing.assert_allclose(S.toarray(), F, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(task.sparse_jacobian(p, exact=False).toarray(), task.jacobian(p))


def test_obstacle_exact_sparse_jacobian_hand_scene_rows():
    p, task = obstacle_scene()
    active = task.active(p)
    np.testing.assert_array_equal(active, [0, 1, 2, 3, 4, 6, 7])
    c = task.closest(p)
    np.testing.assert_array_equal(c.index[[0, 1, 2, 6, 7]], [1, 0, 1, 7, 6])
    S = task.sparse_jacobian(p, exact=True).toarray()
    np.testing.assert_allclose(S, task.full_jacobian(p), rtol=0, atol=1e-15)
    # the cross terms: row of robot i carries -r_i on its obstacle robot's columns
    r = (p[2] - p[1]) / np.linalg.norm(p[2] - p[1])
    np.testing.assert_allclose(S[2, 4:6], r)
    np.testing.assert_allclose(S[2, 2:4], -r)
    # mutual pair 0-1: both rows are the gradient of the same distance |p_0 - p_1| (rank 1)
    np.testing.assert_allclose(S[0], S[1], atol=1e-15)
    np.testing.assert_allclose(S[0, :4], [-1.0, 0.0, 1.0, 0.0], atol=1e-15)
    # the inexact one has no cross terms
    S0 = task.sparse_jacobian(p, exact=False).toarray()
    assert S0[2, 2:4].tolist() == [0.0, 0.0] and S0[0, 2:4].tolist() == [0.0, 0.0]


def test_obstacle_exact_sparse_jacobian_matches_finite_differences_hand_scene():
    p, task = obstacle_scene()
    S = task.sparse_jacobian(p, exact=True).toarray()
    np.testing.assert_allclose(S, fd_jacobian(task.value, p, h=1e-6), rtol=1e-6, atol=1e-6)


@SOME
@given(kind=st.sampled_from(ROW_TASKS + ["ObstacleAvoidance"]), seed=SEEDS, n=st.integers(1, 25))
def test_sparse_jacobian_matches_finite_differences(kind, seed, n):
    rng = np.random.default_rng(seed)
    if kind == "ObstacleAvoidance":
        scene = fd_safe_obstacle(rng, n, 1.0)
        assume(scene is not None)
        p, task = scene
    elif kind == "Perimeter":
        task = make_task(kind, rng)
        p = polygon_positions(rng, n, 1.0, target=task.target)  # stable angle order
    else:
        task = make_task(kind, rng)
        p = rng.uniform(-1, 1, (n, 2))
    S = task.sparse_jacobian(p, exact=True).toarray()
    np.testing.assert_allclose(S, fd_jacobian(task.value, p, h=1e-6), rtol=1e-6, atol=1e-6)


def test_obstacle_sparse_jacobian_no_active_rows():
    task = ObstacleAvoidance(points=[[10.0, 10.0]], safe_distance=0.1)
    p = np.array([[0.0, 0.0], [1.0, 0.0]])
    for exact in (True, False):
        S = task.sparse_jacobian(p, exact=exact)
        assert S.shape == (0, 4) and S.format == "csr"


# ------------------------------------------------------------------------------------------------
# 2. null_basis
# ------------------------------------------------------------------------------------------------
@SOME
@given(kind=st.sampled_from(ROW_TASKS), seed=SEEDS, n=st.integers(1, 30))
def test_null_basis_orthonormal_and_spans_null_space(kind, seed, n):
    rng = np.random.default_rng(seed)
    task = make_task(kind, rng)
    p = rng.uniform(-1, 1, (n, 2))
    B = task.null_basis(p)
    if kind not in ("RigidFormation", "MoveToGoal"):
        assert B is None
        return
    J = task.jacobian(p)
    q = 2 if kind == "RigidFormation" else 0
    assert B.shape == (2 * n, q)
    np.testing.assert_allclose(B.T @ B, np.eye(q), atol=1e-12)
    np.testing.assert_allclose(J @ B, 0.0, atol=1e-12)
    # dim N(J) = q: B B^T is the dense null projector
    np.testing.assert_allclose(B @ B.T, np.eye(2 * n) - np.linalg.pinv(J) @ J, atol=1e-10)
    if kind == "RigidFormation":  # the common translations
        np.testing.assert_allclose(B[0::2, 0], 1 / np.sqrt(n))
        np.testing.assert_allclose(B[1::2, 1], 1 / np.sqrt(n))


# ------------------------------------------------------------------------------------------------
# 3. augmented_jacobian
# ------------------------------------------------------------------------------------------------
def test_augmented_jacobian_is_the_stack_of_the_task_jacobians():
    p, obst = obstacle_scene()
    tasks = [obst, Barycenter(), Circle(center=(1.0, 1.0)), RigidFormation()]
    J = augmented_jacobian(p, tasks)
    assert J.format == "csr"
    np.testing.assert_allclose(J.toarray(), stacked(p, tasks), atol=1e-15)
    J0 = augmented_jacobian(p, tasks, exact=False)
    np.testing.assert_allclose(J0.toarray(), np.vstack([t.jacobian(p) for t in tasks]), atol=1e-15)
    E = augmented_jacobian(p, [])
    assert E.shape == (0, 2 * p.shape[0])


# ------------------------------------------------------------------------------------------------
# 4. augmented_null_project against the dense reference
# ------------------------------------------------------------------------------------------------
KINDS = ROW_TASKS + ["PointObstacle", "SegmentObstacle", "Obstacle"]


@st.composite
def scenes(draw):
    """(p, tasks, v) on the 5 cm grid; see the module docstring."""
    n = draw(st.integers(1, 30))
    seed = draw(SEEDS)
    kinds = draw(st.lists(st.sampled_from(KINDS), unique=True, max_size=5))
    spread = draw(st.sampled_from([4, 10, 30]))  # grid cells per side: small = crowded
    coincident = draw(st.booleans())
    on_obstacle = draw(st.booleans())
    rng = np.random.default_rng(seed)
    p = rng.integers(0, spread + 1, (n, 2)) * GRID
    if coincident and n >= 2:
        p[1] = p[0]
    pts = rng.integers(0, spread + 1, (2, 2)) * GRID
    if on_obstacle:
        pts[0] = p[-1]
    y = int(rng.integers(0, spread + 1)) * GRID
    x0, x1 = sorted(rng.choice(spread + 1, 2, replace=False) * GRID)
    segs = np.array([[[x0, y], [x1, y]], [[y, x0], [y, x1]]])  # one horizontal, one vertical
    if on_obstacle and n >= 3:
        p[2] = [x0, y]  # a robot exactly on a segment (at its end point)
    c = rng.integers(0, spread + 1, 2) * GRID
    tasks = []
    for k in kinds:
        if k == "Circle":
            tasks.append(Circle(center=c))
        elif k == "Perimeter":
            tasks.append(Perimeter(target=c))
        elif k.endswith("Obstacle"):
            kw = dict(safe_distance=0.1, activation_range=0.2)
            if k == "PointObstacle":
                tasks.append(ObstacleAvoidance(points=pts, **kw))
            elif k == "SegmentObstacle":
                tasks.append(ObstacleAvoidance(segments=segs, **kw))
            else:
                tasks.append(ObstacleAvoidance(points=pts, segments=segs, **kw))
        else:
            tasks.append(make_task(k, rng))
    v = rng.normal(size=(n, 2))
    return p, tasks, v


def _label(p, tasks):
    for t in tasks:
        if isinstance(t, ObstacleAvoidance):
            c = t.closest(p)
            act = t.active(p)
            robot = act[c.kind[act] == KIND_ROBOT]
            mutual = [i for i in robot if c.index[c.index[i]] == i]
            event(f"robot rows: {robot.size > 0}")
            event(f"mutual pairs: {len(mutual) > 0}")


@MANY
@given(scene=scenes())
def test_augmented_projection_properties(scene):
    p, tasks, v = scene
    out = augmented_null_project(p, tasks, v)
    assert out.shape == v.shape and np.isfinite(out).all()
    scale = max(1.0, np.abs(v).max())
    for t in tasks:
        J = exact_jacobian(t, p)
        if J.shape[0]:
            np.testing.assert_allclose(J @ out.reshape(-1), 0.0, atol=TOL * scale * 10)
    # idempotent, orthogonal projection: result orthogonal to v - result
    np.testing.assert_allclose(augmented_null_project(p, tasks, out), out, atol=TOL * scale)
    assert abs(float(np.sum(out * (v - out)))) <= TOL * scale**2 * v.size
    assert np.sum(out * out) <= np.sum(v * v) * (1 + 1e-12) + 1e-300
    # linear
    np.testing.assert_allclose(augmented_null_project(p, tasks, 2.5 * v), 2.5 * out,
                               atol=TOL * scale)


@MANY
@given(scene=scenes())
def test_augmented_projection_equals_dense_reference(scene):
    p, tasks, v = scene
    _label(p, tasks)
    out = augmented_null_project(p, tasks, v)
    ref = dense_project(p, tasks, v)
    np.testing.assert_allclose(out, ref, rtol=0, atol=TOL * max(1.0, np.abs(v).max()))
    # also accepts the flat (2n,) layout
    np.testing.assert_allclose(augmented_null_project(p, tasks, v.reshape(-1)), out, atol=0)
    # both implementations (small dense SVD and the O(n) structured path) agree with the reference
    from nsb_gym.controllers.projection import null_projector

    for structured in (True, False):
        got = null_projector(p, tasks, structured=structured).project(v)
        np.testing.assert_allclose(got, ref, rtol=0, atol=TOL * max(1.0, np.abs(v).max()))


def test_dense_reference_scene_covers_the_hard_cases():
    # robot-robot rows, mutual pairs (2-robot clusters), coincident robots, robot on obstacle
    p = np.array([[0.0, 0.0], [0.05, 0.0], [0.05, 0.0], [0.2, 0.1], [0.35, 0.1], [0.5, 0.5],
                  [1.0, 1.0], [1.0, 1.1]])
    obst = ObstacleAvoidance(points=[[0.5, 0.5], [0.9, 1.2]], segments=[[[0.0, -0.1], [1.0, -0.1]]],
                             safe_distance=0.1, activation_range=0.2)
    c = obst.closest(p)
    act = obst.active(p)
    assert (c.kind[act] == KIND_ROBOT).sum() >= 4
    assert c.index[c.index[3]] == 3  # 3-4 mutual pair
    v = np.random.default_rng(0).normal(size=p.shape)
    for tasks in ([obst], [obst, Barycenter()], [obst, Circle(center=(0.5, 0.4))],
                  [obst, Barycenter(), Circle(center=(0.5, 0.4)), Perimeter(target=(0.5, 0.4))],
                  [obst, RigidFormation()], [obst, Variance(), AxisVariance()]):
        out = augmented_null_project(p, tasks, v)
        np.testing.assert_allclose(out, dense_project(p, tasks, v), atol=TOL)
        np.testing.assert_allclose(stacked(p, tasks) @ out.reshape(-1), 0.0, atol=TOL)


def test_augmented_is_not_the_nested_product():
    # null spaces of the barycenter and of a circle task are not orthogonal: N_b N_c v leaves
    # the circle task velocity changed, N_A v changes neither
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 1, (4, 2))
    v = rng.normal(size=(4, 2))
    bary, circ = Barycenter(), Circle(center=(0.3, 0.2))
    Jb, Jc = bary.jacobian(p), circ.jacobian(p)
    nested = bary.null_project(p, circ.null_project(p, v))
    aug = augmented_null_project(p, [bary, circ], v)
    assert np.abs(Jc @ nested.reshape(-1)).max() > 1e-3  # nested violates J_c (N_b N_c v) = 0
    np.testing.assert_allclose(Jb @ aug.reshape(-1), 0.0, atol=TOL)
    np.testing.assert_allclose(Jc @ aug.reshape(-1), 0.0, atol=TOL)
    assert np.abs(aug - nested).max() > 1e-3
    # and the other order violates J_b
    nested2 = circ.null_project(p, bary.null_project(p, v))
    assert np.abs(Jb @ nested2.reshape(-1)).max() > 1e-3
    np.testing.assert_allclose(augmented_null_project(p, [circ, bary], v), aug, atol=TOL)


# ------------------------------------------------------------------------------------------------
# 5. identity cases and bad input
# ------------------------------------------------------------------------------------------------
def test_no_task_or_no_active_rows_gives_identity():
    p = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 2.0]])
    v = np.array([[1.0, -2.0], [0.5, 0.3], [-1.0, 4.0]])
    out = augmented_null_project(p, [], v)
    np.testing.assert_array_equal(out, v)
    assert out is not v
    far = ObstacleAvoidance(points=[[50.0, 50.0]], safe_distance=0.1, avoid_robots=False)
    assert far.value(p).shape == (0,)
    np.testing.assert_array_equal(augmented_null_project(p, [far], v), v)
    np.testing.assert_array_equal(augmented_null_project(p, [far, far], v), v)
    # a single robot: variance has a zero row; a robot on the circle centre has a zero row
    p1, v1 = np.array([[0.3, 0.4]]), np.array([[1.0, 2.0]])
    np.testing.assert_array_equal(augmented_null_project(p1, [Variance()], v1), v1)
    np.testing.assert_array_equal(augmented_null_project(p1, [Circle(center=(0.3, 0.4))], v1), v1)
    # robot exactly on its obstacle: zero row
    on = ObstacleAvoidance(points=[[0.3, 0.4]], safe_distance=0.1, avoid_robots=False)
    np.testing.assert_array_equal(augmented_null_project(p1, [on], v1), v1)


def test_move_to_goal_leaves_nothing():
    p = np.array([[0.0, 0.0], [1.0, 0.5]])
    v = np.ones((2, 2))
    np.testing.assert_array_equal(augmented_null_project(p, [MoveToGoal()], v), np.zeros((2, 2)))
    out = augmented_null_project(p, [RigidFormation(), Barycenter()], v)
    np.testing.assert_allclose(out, 0.0, atol=1e-15)
    out = augmented_null_project(p, [RigidFormation()], np.array([[1.0, 0.0], [3.0, 2.0]]))
    np.testing.assert_allclose(out, [[2.0, 1.0], [2.0, 1.0]], atol=1e-15)


@pytest.mark.parametrize("v, match", [
    (np.zeros((3, 2)), r"v: expected shape \(2, 2\)"),
    (np.zeros(3), r"v: expected shape"),
    (np.array([[np.nan, 0.0], [0.0, 0.0]]), "v: contains NaN"),
    (np.array([[np.inf, 0.0], [0.0, 0.0]]), "v: contains NaN or inf"),
])
def test_bad_velocity_raises(v, match):
    p = np.zeros((2, 2))
    with pytest.raises(ValueError, match=match):
        augmented_null_project(p, [Barycenter()], v)


@pytest.mark.parametrize("p, match", [
    (np.array([[np.nan, 0.0], [1.0, 0.0]]), "p: contains NaN"),
    (np.zeros((2, 3)), r"p: expected an \(n, 2\) array"),
    (np.zeros((0, 2)), r"p: expected an \(n, 2\) array"),
])
def test_bad_positions_raise(p, match):
    with pytest.raises(ValueError, match=match):
        augmented_null_project(p, [Barycenter()], np.zeros((2, 2)))
    if np.asarray(p).ndim == 2 and p.shape[1] == 2 and p.shape[0]:
        with pytest.raises(ValueError, match=match):
            augmented_jacobian(p, [Barycenter()])


@pytest.mark.parametrize("rtol", [0.0, 1.0, -1e-9, 2.0, np.nan, np.inf])
def test_bad_rtol_raises(rtol):
    p = np.array([[0.0, 0.0], [1.0, 0.0]])
    with pytest.raises(ValueError, match="rtol: expected a float in"):
        augmented_null_project(p, [Barycenter()], np.ones((2, 2)), rtol=rtol)


# ------------------------------------------------------------------------------------------------
# 6. scaling (no timing): n = 2000 never builds a (2n)^2 array
# ------------------------------------------------------------------------------------------------
def test_large_team_runs_sparse():
    n = 2000
    rng = np.random.default_rng(11)
    p = rng.uniform(0, 20, (n, 2))
    v = rng.normal(size=(n, 2))
    obst = ObstacleAvoidance(points=rng.uniform(0, 20, (50, 2)),
                             segments=[[[1.0, 1.0], [19.0, 1.0]], [[5.0, 2.0], [5.0, 18.0]]],
                             safe_distance=0.3, activation_range=0.5)
    tasks = [obst, Barycenter(), Circle(center=(10.0, 10.0))]
    act = obst.active(p)
    assert (obst.closest(p).kind[act] == KIND_ROBOT).sum() > 500  # many robot-robot rows
    tracemalloc.start()
    try:
        out = augmented_null_project(p, tasks, v)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    dense_bytes = (2 * n) ** 2 * 8  # 128 MB
    assert peak < dense_bytes / 4, f"peak {peak / 1e6:.1f} MB suggests a dense (2n)^2 array"
    assert out.shape == (n, 2) and np.isfinite(out).all()
    J = augmented_jacobian(p, tasks)
    assert sparse.issparse(J) and J.shape == (act.size + 2 + n, 2 * n)
    assert np.abs(J @ out.reshape(-1)).max() < 1e-9
    assert np.abs(out).max() > 0.1  # not trivially zero


# ------------------------------------------------------------------------------------------------
# 7. regressions of defects found while writing these tests (fixed)
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["nearly_parallel_rows", "tiny_row"])
def test_regression_single_robot_rank_tolerance(case):
    if case == "nearly_parallel_rows":
        # circle row (1, 0); obstacle row at 1e-5 rad from it: sigma ratio ~7e-6 >> rtol = 1e-9
        p = np.array([[1.0, 0.0]])
        tasks = [Circle(center=(0.0, 0.0)),
                 ObstacleAvoidance(points=[[1.1, 1e-6]], safe_distance=0.5, avoid_robots=False)]
        v = np.array([[0.3, 0.7]])
    else:
        # a 1e-7 m circle row: singular value 1e-7 >> the absolute 1e-12
        p = np.array([[1e-7, 0.0]])
        tasks = [Circle(center=(0.0, 0.0))]
        v = np.array([[1.0, 0.0]])
    out = augmented_null_project(p, tasks, v)
    J = stacked(p, tasks)
    assert numerical_rank(J) == J.shape[0]  # the rows are independent at rtol = 1e-9
    # the dense reference itself carries ~1e-11 of round-off here (sigma ratio 7e-6)
    np.testing.assert_allclose(out, dense_project(p, tasks, v), atol=1e-10)
    assert np.abs(J @ out.reshape(-1)).max() <= 1e-12


def test_regression_redundant_global_rows():
    # variance row = (2/n) * sum of the rows of a circle centred on the barycenter: redundant
    p = np.array([[0.95, 0.9], [0.1, 0.3], [0.45, 1.05]])
    v = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 0.2]])
    tasks = [Circle(center=p.mean(axis=0)), Variance()]
    J = stacked(p, tasks)
    assert numerical_rank(J) == 3  # 4 rows, rank 3: null space of dimension 3
    ref = dense_project(p, tasks, v)
    out = augmented_null_project(p, tasks, v)
    np.testing.assert_allclose(J @ ref.reshape(-1), 0.0, atol=1e-12)  # the reference is fine
    np.testing.assert_allclose(out, ref, atol=1e-9)  # was ~1.9 off before the fix
    np.testing.assert_allclose(J @ out.reshape(-1), 0.0, atol=1e-12)  # was ~0.78
