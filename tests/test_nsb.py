"""NSB composition (3.6-3.8), the baselines of 3.1, saturation, and the thesis' results of 3.4.1
and 4.2, checked against dense references built from ``jacobian()`` and ``np.linalg.pinv``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import FEW, PROPS, apply_gain, dense_null, dense_pinv, nsb_reference, spd
from hypothesis import assume, given
from hypothesis import strategies as st

from nsb_gym.controllers import (
    METHODS,
    AxisVariance,
    Barycenter,
    Circle,
    InvalidInput,
    MoveToGoal,
    ObstacleAvoidance,
    Perimeter,
    RigidFormation,
    Variance,
    combine,
    compose,
    compose_terms,
    layered,
    motor_schema,
    saturate,
)

SEEDS = st.integers(0, 2**32 - 1)
SCALES = st.floats(0.2, 5.0)
KINDS = ["Barycenter", "Variance", "AxisVariance", "RigidFormation", "Circle", "Perimeter",
         "MoveToGoal", "ObstacleAvoidance"]


def build(kind, rng, scale):
    if kind == "Circle":
        return Circle(center=rng.uniform(-scale, scale, 2))
    if kind == "Perimeter":
        return Perimeter(target=rng.uniform(-0.3 * scale, 0.3 * scale, 2))
    if kind == "ObstacleAvoidance":
        return ObstacleAvoidance(points=rng.uniform(-scale, scale, (3, 2)),
                                 segments=rng.uniform(-scale, scale, (1, 2, 2)),
                                 safe_distance=0.2 * scale, activation_range=0.5 * scale,
                                 avoid_robots=True)
    return {"Barycenter": Barycenter, "Variance": Variance, "AxisVariance": AxisVariance,
            "RigidFormation": RigidFormation, "MoveToGoal": MoveToGoal}[kind]()


def well_conditioned(task, p, smin):
    """No damped row: every singular value of J above ``smin`` (RigidFormation is never damped:
    its J^+ = J is exact by construction, with two structural zero singular values)."""
    J = task.jacobian(p)
    if J.shape[0] == 0:
        return False
    if isinstance(task, RigidFormation):
        return True
    return np.linalg.svd(J, compute_uv=False).min() > smin


def draw(rng, kinds, n, scale, smin=0.05):
    """Common positions and one task per kind, all well conditioned (or None)."""
    for _ in range(60):
        p = rng.uniform(-scale, scale, (n, 2))
        tasks = [build(k, rng, scale) for k in kinds]
        if all(well_conditioned(t, p, smin) for t in tasks):
            return p, tasks
    return None


def random_targets(rng, task, p, gain_kind, feedforward):
    sig = task.value(p)
    m = sig.shape[0]
    sd = sig + rng.normal(size=m) * 0.3
    sdd = rng.normal(size=m) if feedforward else None
    task.gain = float(rng.uniform(0.1, 5.0)) if gain_kind == "scalar" else spd(rng, m)
    x = apply_gain(task.gain, sd - sig) + (0 if sdd is None else sdd)
    return sd, sdd, x


# ------------------------------------------------------------------------------------------------
# 2. Properties of a single task
# ------------------------------------------------------------------------------------------------
@PROPS
@given(kind=st.sampled_from(KINDS), seed=SEEDS, n=st.integers(2, 50), scale=SCALES,
       gain_kind=st.sampled_from(["scalar", "matrix"]), ff=st.booleans())
def test_task_properties(kind, seed, n, scale, gain_kind, ff):
    rng = np.random.default_rng(seed)
    drawn = draw(rng, [kind], n, scale)
    assume(drawn is not None)
    p, (task,) = drawn
    J = task.jacobian(p)
    sd, sdd, x = random_targets(rng, task, p, gain_kind, ff)
    vel = task.velocity(p, sd, sdd)
    assert vel.shape == (n, 2)
    tol = 1e-9 * (1 + np.abs(x).max())
    # the task is exactly met (3.3.1): J v = sigma_d_dot + Lambda (sigma_d - sigma)
    if isinstance(task, RigidFormation):
        # rank 2n - 2: only the centred part of x is reachable; J^+ = J, J idempotent
        np.testing.assert_allclose(J @ vel.reshape(-1), J @ x, atol=tol)
    else:
        np.testing.assert_allclose(J @ vel.reshape(-1), x, atol=tol)
    # the velocity is the exact minimum-norm solution
    np.testing.assert_allclose(vel.reshape(-1), dense_pinv(J) @ x, atol=tol)

    v = rng.normal(size=(n, 2))
    Nv = task.null_project(p, v)
    assert Nv.shape == (n, 2)
    np.testing.assert_allclose(J @ Nv.reshape(-1), 0.0, atol=1e-9)
    np.testing.assert_allclose(task.null_project(p, Nv), Nv, atol=1e-9)
    np.testing.assert_allclose(Nv.reshape(-1), dense_null(J) @ v.reshape(-1), atol=1e-9)
    # flat (2n,) velocities are accepted too
    np.testing.assert_allclose(task.null_project(p, v.reshape(-1)), Nv, atol=0)
    # sigma == sigma_d and no feed-forward: exactly zero velocity
    assert np.all(task.velocity(p, task.value(p)) == 0)


# ------------------------------------------------------------------------------------------------
# 3. Damping only below the threshold: exact pseudo-inverse where s_min > 0.1
# ------------------------------------------------------------------------------------------------
@PROPS
@given(kind=st.sampled_from(KINDS), seed=SEEDS, n=st.integers(1, 50),
       scale=st.floats(0.02, 3.0))
def test_velocity_is_exact_pinv_away_from_singularities(kind, seed, n, scale):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (n, 2))
    task = build(kind, rng, scale)
    J = task.jacobian(p)
    s = np.linalg.svd(J, compute_uv=False) if J.size else np.array([np.inf])
    s = s[s > 1e-9]
    assume(J.shape[0] > 0 and s.size > 0 and s.min() > 0.1)
    # rows that are exactly zero (n = 1 spread tasks) are handled by the damped branch and give 0
    sig = task.value(p)
    sd = sig + rng.normal(size=sig.shape[0])
    vel = task.velocity(p, sd)
    np.testing.assert_allclose(vel.reshape(-1), np.linalg.pinv(J) @ (sd - sig), atol=1e-6)


# ------------------------------------------------------------------------------------------------
# 2. Composition against the dense reference v1 + N1 (v2 + N2 v3 ...)
# ------------------------------------------------------------------------------------------------
@PROPS
@given(seed=SEEDS, n=st.integers(3, 40), scale=SCALES,
       kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=4),
       gain_kind=st.sampled_from(["scalar", "matrix"]), ff=st.booleans())
def test_compose_matches_dense_reference(seed, n, scale, kinds, gain_kind, ff):
    rng = np.random.default_rng(seed)
    drawn = draw(rng, kinds, n, scale)
    assume(drawn is not None)
    p, tasks = drawn
    entries, stack = [], []
    for task in tasks:
        sd, sdd, _ = random_targets(rng, task, p, gain_kind, ff)
        entries.append((task, sd, sdd, task.gain))
        stack.append((task, sd, sdd) if ff else (task, sd))
    ref, vs, Ns = nsb_reference(p, entries)
    v = compose(p, stack)
    scale_v = 1 + np.abs(ref).max()
    np.testing.assert_allclose(v, ref, atol=1e-8 * scale_v)
    np.testing.assert_array_equal(combine(p, stack, "nsb"), v)

    terms = compose_terms(p, stack)
    np.testing.assert_allclose(terms.velocity, v, atol=1e-12 * scale_v)
    np.testing.assert_allclose(np.sum([t.contribution for t in terms.levels], axis=0), v,
                               atol=1e-12 * scale_v)
    # contribution of level i = N_1 ... N_{i-1} v_i (dense)
    P = np.eye(2 * n)
    for k, (lvl, (task, sd, sdd, _)) in enumerate(zip(terms.levels, entries, strict=True)):
        np.testing.assert_allclose(lvl.contribution.reshape(-1), P @ vs[k], atol=1e-8 * scale_v)
        np.testing.assert_allclose(lvl.velocity, task.velocity(p, sd, sdd), atol=0)
        np.testing.assert_allclose(lvl.sigma, task.value(p), atol=0)
        np.testing.assert_allclose(lvl.error, task.error(p, sd), atol=0)
        P = P @ Ns[k]
    assert len(terms.errors) == len(tasks)
    # the primary task is met by the whole output; lower levels are invisible to it
    J1 = tasks[0].jacobian(p)
    lower = np.sum([t.contribution for t in terms.levels[1:]], axis=0) if len(tasks) > 1 else None
    if lower is not None:
        np.testing.assert_allclose(J1 @ lower.reshape(-1), 0.0, atol=1e-9 * scale_v)
    x1 = apply_gain(tasks[0].gain, entries[0][1] - tasks[0].value(p))
    if entries[0][2] is not None:
        x1 = x1 + entries[0][2]
    target = J1 @ x1 if isinstance(tasks[0], RigidFormation) else x1
    np.testing.assert_allclose(J1 @ v.reshape(-1), target, atol=1e-8 * scale_v)


def test_full_rank_primary_subsumes_lower_tasks():
    # 3.2: with a full-rank J1 the null space is empty and v2 is filtered out entirely
    rng = np.random.default_rng(4)
    p = rng.normal(size=(4, 2))
    goal = rng.normal(size=(4, 2))
    stack = [(MoveToGoal(), goal), (Barycenter(), [5.0, 5.0]), (AxisVariance(), [1.0, 2.0])]
    np.testing.assert_array_equal(compose(p, stack), goal - p)
    # and a lower level does change the output when the primary leaves room
    stack2 = [(Barycenter(), p.mean(axis=0)), (AxisVariance(), [1.0, 2.0])]
    assert np.abs(compose(p, stack2)).max() > 0.1


# ------------------------------------------------------------------------------------------------
# 4. Non-conflict results of 4.2
# ------------------------------------------------------------------------------------------------
@PROPS
@given(seed=SEEDS, n=st.integers(2, 50), scale=SCALES)
def test_thesis_non_conflict_results(seed, n, scale):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (n, 2))
    Jb = Barycenter().jacobian(p)
    Jv1 = Variance().jacobian(p)
    Jv = AxisVariance().jacobian(p)
    Jf = RigidFormation().jacobian(p)
    Nb = dense_null(Jb)
    # the closed forms: Jb^+ stacks identities (4.1); the projector subtracts the mean (4.2)
    np.testing.assert_allclose(dense_pinv(Jb), np.tile(np.eye(2), (n, 1)), atol=1e-12)
    np.testing.assert_allclose(Nb, np.kron(np.eye(n) - 1.0 / n, np.eye(2)), atol=1e-12)
    def assert_zero(A, B):  # A @ B == 0 up to rounding relative to the factors
        np.testing.assert_allclose(A @ B, 0.0,
                                   atol=1e-12 * (1 + np.abs(A).max()) * (1 + np.abs(B).max()))
    # 4.2.1: R(Jv^+) in N(Jb)
    assert_zero(Jb, dense_pinv(Jv1))
    # 4.2.2: Jv Jb^+ = 0 (4.28) and R(Jv^+) in N(Jb)
    assert_zero(Jv, dense_pinv(Jb))
    assert_zero(Jb, dense_pinv(Jv))
    # 4.2.3: Jf = N(Jb) (4.32) and Jf Jb^+ = 0
    np.testing.assert_allclose(Jf, Nb, atol=1e-12)
    assert_zero(Jf, dense_pinv(Jb))
    # ... and J^+ = J for the formation (symmetric idempotent)
    np.testing.assert_allclose(dense_pinv(Jf), Jf, atol=1e-10)
    # a conflicting pair for contrast: circle about a fixed centre vs barycenter
    Js = Circle(center=(0.0, 0.0)).jacobian(p)
    assert np.abs(Js @ dense_pinv(Jb)).max() > 1e-6


def _integrate(p, stack_fn, steps=400, dt=0.05):
    p = np.array(p, dtype=float)
    for _ in range(steps):
        p = p + dt * compose(p, stack_fn(p))
    return p


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_barycenter_axis_variance_converges(seed):
    rng = np.random.default_rng(seed)
    p0 = rng.uniform(0.0, 2.0, (6, 2))  # a 2 m arena, mission 1 (a) values
    sb, sv = np.array([0.80, 1.70]), np.array([0.0180, 0.0180])
    bary, var = Barycenter(gain=1.0), AxisVariance(gain=np.eye(2))
    p = _integrate(p0, lambda q: [(bary, sb), (var, sv)])
    np.testing.assert_allclose(bary.value(p), sb, atol=1e-6)
    np.testing.assert_allclose(var.value(p), sv, atol=1e-6)
    # the reverse priority converges as well (the tasks do not conflict)
    p = _integrate(p0, lambda q: [(var, sv), (bary, sb)])
    np.testing.assert_allclose(bary.value(p), sb, atol=1e-6)
    np.testing.assert_allclose(var.value(p), sv, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_barycenter_rigid_formation_converges(seed):
    rng = np.random.default_rng(seed)
    n = 5
    p0 = rng.uniform(0.0, 2.0, (n, 2))
    sb = np.array([0.60, 0.70])
    a = np.deg2rad(-25.0)
    offsets = 0.30 * (np.arange(n) - (n - 1) / 2)[:, None] * np.array([np.cos(a), np.sin(a)])
    bary, form = Barycenter(gain=np.eye(2)), RigidFormation(gain=np.eye(2 * n))
    p = _integrate(p0, lambda q: [(bary, sb), (form, offsets)])
    np.testing.assert_allclose(p.mean(axis=0), sb, atol=1e-6)
    np.testing.assert_allclose(p - p.mean(axis=0), offsets, atol=1e-6)
    np.testing.assert_allclose(p, sb + offsets, atol=1e-6)
    # the swap of mission 2 (a): reversed order, barycenter unchanged throughout
    traj_bary = []

    def stack(q):
        traj_bary.append(q.mean(axis=0))
        return [(bary, sb), (form, offsets[::-1])]
    p2 = _integrate(p, stack)
    np.testing.assert_allclose(p2, sb + offsets[::-1], atol=1e-6)
    np.testing.assert_allclose(np.array(traj_bary), np.broadcast_to(sb, (len(traj_bary), 2)),
                               atol=1e-9)


# ------------------------------------------------------------------------------------------------
# 5. Figs 3.5-3.8: obstacle avoidance (primary) + move to goal, single robot
# ------------------------------------------------------------------------------------------------
D_SAFE, R_ACT, LAM1 = 0.08, 0.10, 10.0


def _fig_tasks(obstacle=(0.0, 0.0)):
    obs = ObstacleAvoidance(points=[obstacle], safe_distance=D_SAFE, activation_range=R_ACT,
                            avoid_robots=False, gain=LAM1)
    return obs, MoveToGoal(gain=1.0)


@pytest.mark.parametrize("theta", [np.pi, 0.8 * np.pi, 1.3 * np.pi, 2.0])
def test_fig38_nsb_slides_tangentially_on_the_safety_circle(theta):
    obs, goal_task = _fig_tasks()
    r = np.array([np.cos(theta), np.sin(theta)])
    p = (D_SAFE * r)[None]
    assert obs.value(p)[0] == pytest.approx(D_SAFE, abs=1e-15)
    # the goal lies behind the obstacle, offset from the line robot-obstacle
    t = np.array([-r[1], r[0]])
    goal = -0.2 * r + 0.03 * t
    stack = [(obs, None), (goal_task, goal)]
    v1 = obs.velocity(p, None)
    v2 = goal_task.velocity(p, goal)
    assert v2[0] @ r < 0  # the goal velocity points into the obstacle
    v = compose(p, stack)
    assert abs(v[0] @ r) < 1e-15  # tangential: the distance is not changed
    assert np.linalg.norm(v) > 1e-3
    np.testing.assert_allclose(v, v1 + (v2 - r * (v2[0] @ r)), atol=1e-15)
    # motor schema: the plain sum, with a component into the circle
    ms = motor_schema(p, stack)
    np.testing.assert_allclose(ms, v1 + v2, atol=1e-15)
    assert ms[0] @ r < -1e-3
    # the thesis weights (1.2, 0.4) with a saturated norm (Fig. 3.7)
    ms2 = motor_schema(p, stack, weights=[1.2, 0.4], max_speed=0.05)
    np.testing.assert_allclose(ms2, saturate(1.2 * v1 + 0.4 * v2, 0.05), atol=1e-15)
    # layered: at sigma = d the obstacle output is zero, so it does not subsume the goal task
    # (this is what produces the saw-tooth of Fig. 3.11: the goal pushes the robot back in)
    np.testing.assert_allclose(layered(p, stack), v2, atol=0)


@pytest.mark.parametrize("dist", [0.05, 0.07, 0.09])
def test_fig36_layered_executes_only_the_obstacle_task(dist):
    obs, goal_task = _fig_tasks()
    r = np.array([-1.0, 0.0])
    p = (dist * r)[None]
    goal = np.array([0.2, 0.03])
    stack = [(obs, None), (goal_task, goal)]
    v1 = obs.velocity(p, None)
    np.testing.assert_allclose(v1, LAM1 * (D_SAFE - dist) * r[None], atol=1e-15)  # (4.25)
    lay = layered(p, stack)
    np.testing.assert_array_equal(lay, v1)  # Task 1 subsumes Task 2, the goal is ignored
    assert abs(lay[0, 1]) == 0  # purely radial
    if dist < D_SAFE:
        assert lay[0] @ r > 0  # pushes straight out
    else:
        assert lay[0] @ r < 0  # between d and R it drives the distance down to d
    # NSB: the radial component is exactly the obstacle's, the goal only adds a tangent
    v = compose(p, stack)
    assert v[0] @ r == pytest.approx(v1[0] @ r, abs=1e-15)
    assert abs(v[0, 1]) > 1e-3
    # motor schema: the goal's radial component corrupts the primary task
    ms = motor_schema(p, stack)
    assert abs(ms[0] @ r - v1[0] @ r) > 1e-2
    # combine dispatches to the three schemes
    np.testing.assert_array_equal(combine(p, stack, "layered"), lay)
    np.testing.assert_array_equal(combine(p, stack, "motor_schema"), ms)
    np.testing.assert_array_equal(combine(p, stack, "nsb"), v)
    # and forwards keyword arguments
    np.testing.assert_array_equal(combine(p, stack, "motor_schema", max_speed=0.01),
                                  saturate(ms, 0.01))


def _simulate_3_4_2(method, steps=800, dt=0.05):
    """Move to goal around a point obstacle (3.4.2 values): the supervisor activates obstacle
    avoidance only inside the recognition range and when the obstacle lies in the advancing
    direction (the goal velocity points toward it)."""
    o = np.array([0.20, -0.05])
    goal = np.array([0.40, -0.03])
    obs, goal_task = _fig_tasks(o)
    p = np.zeros((1, 2))
    dists = []
    for _ in range(steps):
        dist = np.linalg.norm(p[0] - o)
        dists.append(dist)
        toward = (p[0] - o) @ (goal - p[0]) < 0
        stack = [(obs, None), (goal_task, goal)] if (dist < R_ACT and toward) else \
            [(goal_task, goal)]
        v = saturate(combine(p, stack, method), 0.05)
        p = p + dt * v
    return np.array(dists), p[0], goal


def test_nsb_keeps_safe_distance_and_motor_schema_does_not():
    d_nsb, p_nsb, goal = _simulate_3_4_2("nsb")
    d_ms, p_ms, _ = _simulate_3_4_2("motor_schema")
    # both reach the goal
    assert np.linalg.norm(p_nsb - goal) < 1e-3
    assert np.linalg.norm(p_ms - goal) < 1e-3
    # both actually went around the obstacle (came within the recognition range)
    assert d_nsb.min() < R_ACT and d_ms.min() < R_ACT
    # NSB slides on the safety circle; motor schema enters it (Fig. 3.12)
    assert d_nsb.min() >= D_SAFE - 1e-3
    assert abs(d_nsb.min() - D_SAFE) < 2e-3
    assert d_ms.min() < D_SAFE - 5e-3


# ------------------------------------------------------------------------------------------------
# Layered baseline: per-vehicle selection
# ------------------------------------------------------------------------------------------------
def test_layered_selects_per_vehicle():
    obs = ObstacleAvoidance(points=[[0.0, 0.0]], safe_distance=0.2, avoid_robots=False)
    bary = Barycenter()
    p = np.array([[0.1, 0.0], [1.0, 1.0], [2.0, -1.0]])
    stack = [(obs, None), (bary, [5.0, 5.0])]
    lay = layered(p, stack)
    np.testing.assert_allclose(lay[0], obs.velocity(p, None)[0])
    np.testing.assert_allclose(lay[1:], bary.velocity(p, [5.0, 5.0])[1:])
    # no active task at all: zero velocity
    np.testing.assert_array_equal(layered(p, [(bary, p.mean(axis=0))]), np.zeros((3, 2)))


# ------------------------------------------------------------------------------------------------
# 8. saturate
# ------------------------------------------------------------------------------------------------
def test_saturate_per_robot_clips_only_fast_robots():
    v = np.array([[0.3, 0.4], [3.0, 4.0], [0.0, 0.0], [-6.0, 8.0]])  # norms 0.5, 5, 0, 10
    s = saturate(v, 1.0)
    np.testing.assert_array_equal(s[[0, 2]], v[[0, 2]])
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), [0.5, 1.0, 0.0, 1.0])
    np.testing.assert_allclose(s[1], v[1] / 5)
    np.testing.assert_allclose(s[3], v[3] / 10)
    # per-robot limits
    s2 = saturate(v, np.array([0.1, 10.0, 1.0, 2.0]))
    np.testing.assert_allclose(np.linalg.norm(s2, axis=1), [0.1, 5.0, 0.0, 2.0])
    # no limit / infinite limit: an equal copy
    for lim in (None, np.inf):
        out = saturate(v, lim)
        np.testing.assert_array_equal(out, v)
        assert out is not v
    np.testing.assert_array_equal(saturate(v, 0.0), np.zeros_like(v))


def test_saturate_uniform_keeps_direction_and_null_space():
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 2, (8, 2))
    bary, var = Barycenter(), AxisVariance()
    # barycenter already met: the NSB output lies in N(Jb)
    u = compose(p, [(bary, p.mean(axis=0)), (var, [2.0, 0.01])])
    Jb = bary.jacobian(p)
    assert np.abs(Jb @ u.reshape(-1)).max() < 1e-12
    peak = np.linalg.norm(u, axis=1).max()
    vmax = 0.3 * peak
    su = saturate(u, vmax, mode="uniform")
    np.testing.assert_allclose(su, u * (vmax / peak), atol=1e-15)
    assert np.linalg.norm(su, axis=1).max() == pytest.approx(vmax)
    np.testing.assert_allclose(Jb @ su.reshape(-1), 0.0, atol=1e-12)
    np.testing.assert_allclose(Jb @ bary.null_project(p, su).reshape(-1), 0.0, atol=1e-12)
    # per-robot clipping does not preserve it here (so the property above is not trivial)
    sp = saturate(u, vmax, mode="per_robot")
    assert np.abs(Jb @ sp.reshape(-1)).max() > 1e-3
    # under the limit: unchanged
    np.testing.assert_array_equal(saturate(u, 2 * peak, mode="uniform"), u)


@pytest.mark.parametrize("kwargs,match", [
    ({"max_speed": 1.0, "mode": "bogus"}, "mode:"),
    ({"max_speed": None, "mode": "bogus"}, "mode:"),
    ({"max_speed": -1.0}, "max_speed:"),
    ({"max_speed": np.nan}, "max_speed:"),
    ({"max_speed": np.ones(2), "mode": "uniform"}, "max_speed:"),
])
def test_saturate_errors(kwargs, match):
    with pytest.raises(InvalidInput, match=match):
        saturate(np.ones((2, 2)), **kwargs)


@pytest.mark.parametrize("bad", [np.ones(4), np.ones((2, 3)), np.ones((2, 2, 3)), np.ones((2, 2, 2, 2))])
def test_saturate_bad_shape(bad):
    with pytest.raises(InvalidInput, match="v:"):
        saturate(bad, 1.0)


# ------------------------------------------------------------------------------------------------
# 6. Degenerate inputs through the full stacks
# ------------------------------------------------------------------------------------------------
def _degenerate_positions():
    return {
        "coincident": np.full((5, 2), 0.3),
        "two_at_one": np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [2.0, 0.5]]),
        "single": np.array([[0.4, -0.2]]),
        "on_obstacle": np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.7]]),
        "at_centre": np.array([[1.0, 1.0], [1.2, 1.0], [1.0, 1.5], [0.4, 1.0]]),
        "flat": np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0]]),
    }


def _full_stacks(p):
    n = p.shape[0]
    obs = ObstacleAvoidance(points=[[0.0, 0.0]], segments=[[[-1.0, 2.0], [3.0, 2.0]]],
                            safe_distance=0.16, activation_range=0.3, avoid_robots=True)
    a = [(obs, None), (Barycenter(), [0.8, 1.7]), (AxisVariance(), [0.018, 0.018]),
         (RigidFormation(), np.zeros((n, 2)))]
    b = [(obs, None), (Barycenter(), [1.0, 1.0]), (Circle(center=(1.0, 1.0)), 0.08),
         (Perimeter(target=(1.0, 1.0)), 2.4)]
    return {"A": a, "B": b}


@pytest.mark.parametrize("case", list(_degenerate_positions()))
@pytest.mark.parametrize("which", ["A", "B"])
def test_degenerate_full_stacks_are_finite(case, which):
    p = _degenerate_positions()[case]
    stack = _full_stacks(p)[which]
    n = p.shape[0]
    w = np.random.default_rng(0).normal(size=(n, 2))
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        outs = [compose(p, stack), compose_terms(p, stack).velocity, layered(p, stack),
                motor_schema(p, stack), motor_schema(p, stack, max_speed=0.4)]
        for task, sd in stack:
            outs += [task.value(p), task.jacobian(p), task.velocity(p, sd),
                     task.null_project(p, w), task.error(p, sd)]
        for m in METHODS:
            outs.append(combine(p, stack, m))
        for o in outs:
            assert np.isfinite(o).all()
        for o in outs[:5]:
            assert o.shape == (n, 2)
        np.testing.assert_allclose(outs[1], outs[0], atol=1e-12)


# ------------------------------------------------------------------------------------------------
# 7. Bad input to the compositions
# ------------------------------------------------------------------------------------------------
P3 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
STACK = [(Barycenter(), [0.0, 0.0]), (Variance(), 1.0)]


@pytest.mark.parametrize("fn", [compose, compose_terms, layered, motor_schema,
                                lambda p, s: combine(p, s, "nsb")])
@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((3, 3)), np.zeros((0, 2)),
                                 [[np.nan, 0.0]]])
def test_compositions_reject_bad_positions(fn, bad):
    with pytest.raises(InvalidInput, match="p:"):
        fn(bad, STACK)


@pytest.mark.parametrize("fn", [compose, compose_terms, layered, motor_schema])
@pytest.mark.parametrize("stack,match", [
    ([], "stack:"),
    (None, "stack:"),
    ([(Barycenter(),)], r"stack\[0\]:"),
    ([(Barycenter(), [0.0, 0.0]), "task"], r"stack\[1\]:"),
    ([(object(), [0.0, 0.0])], r"stack\[0\]:"),
    ([(Barycenter(), [0.0, 0.0, 0.0])], "sigma_d:"),
    ([(Barycenter(), [np.nan, 0.0])], "sigma_d:"),
    ([(Barycenter(), [0.0, 0.0], [1.0])], "sigma_d_dot:"),
])
def test_compositions_reject_bad_stacks(fn, stack, match):
    with pytest.raises(InvalidInput, match=match):
        fn(P3, stack)


def test_combine_unknown_method_and_bad_weights():
    with pytest.raises(InvalidInput, match="method:"):
        combine(P3, STACK, "subsumption")
    with pytest.raises(ValueError, match="method:"):
        combine(P3, STACK, "")
    with pytest.raises(InvalidInput, match="weights:"):
        motor_schema(P3, STACK, weights=[1.0])
    with pytest.raises(InvalidInput, match="weights:"):
        motor_schema(P3, STACK, weights=[1.0, np.nan])
    assert METHODS == ("nsb", "layered", "motor_schema")


@FEW
@given(seed=SEEDS, n=st.integers(2, 30))
def test_motor_schema_is_weighted_sum(seed, n):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0, 2, (n, 2))
    stack = [(Barycenter(), [1.0, 1.0]), (AxisVariance(), [0.1, 0.2]),
             (Circle(center=(1.0, 1.0)), 0.2)]
    w = rng.uniform(0, 2, 3)
    ref = sum(wi * t.velocity(p, sd) for wi, (t, sd) in zip(w, stack, strict=True))
    np.testing.assert_allclose(motor_schema(p, stack, weights=w), ref, atol=1e-12)
