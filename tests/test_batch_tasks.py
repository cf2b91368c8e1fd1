"""Batched NSB tasks and compositions: p (B, n, 2) with ``alive`` (B, n) against the single calls.

Env b of every batched result must equal the single-configuration call on ``p[b][alive[b]]`` to
1e-12 (scaled by the size of the result): values, errors, task velocities (3.6), null-space
projections, the NSB composition (3.7)-(3.8) with its per-level terms, the layered and motor-schema
baselines (3.1) and the saturation. Dead slots hold large finite garbage, which must not leak.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import FEW, PROPS, min_nonzero_sv, polygon_positions, spd
from hypothesis import given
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
    Task,
    TaskDefinitionError,
    Variance,
    combine,
    compose,
    compose_terms,
    layered,
    motor_schema,
    saturate,
)

SEEDS = st.integers(0, 2**32 - 1)
BS = st.integers(1, 6)
NS = st.integers(1, 9)
SCALES = st.floats(0.2, 10.0)
KINDS = ["Barycenter", "Variance", "AxisVariance", "RigidFormation", "Circle", "Perimeter",
         "MoveToGoal"]
CLASSES = {"Barycenter": Barycenter, "Variance": Variance, "AxisVariance": AxisVariance,
           "RigidFormation": RigidFormation, "Circle": Circle, "Perimeter": Perimeter,
           "MoveToGoal": MoveToGoal}
#: rows per robot of the tasks whose row slots belong to robots (the others: m rows per env)
PER_ROBOT = {"RigidFormation": 2, "Circle": 1, "MoveToGoal": 2}
M_AGG = {"Barycenter": 2, "Variance": 1, "AxisVariance": 2, "Perimeter": 1}
SCALAR_OK = {"Variance", "Circle", "Perimeter"}


def close(got, ref, what=""):
    ref = np.asarray(ref, dtype=np.float64)
    atol = 1e-12 * max(1.0, float(np.abs(ref).max(initial=0.0)))
    np.testing.assert_allclose(got, ref, rtol=0, atol=atol, err_msg=what)


# ------------------------------------------------------------------------------------------------
# batches, tasks and desired values
# ------------------------------------------------------------------------------------------------
def make_batch(rng, B, n, scale, degenerate=True):
    """p (B, n, 2) and alive (B, n): random masks with all-dead, single-robot and full envs, some
    envs degenerate (coincident robots, zero spread on an axis, a coincident pair); the dead
    slots hold large finite garbage."""
    p = rng.uniform(-scale, scale, (B, n, 2))
    alive = rng.random((B, n)) < rng.uniform(0.3, 1.0)
    for b in range(B):
        kind = rng.integers(0, 6)
        if kind == 0:
            alive[b] = False
        elif kind == 1:
            alive[b] = False
            alive[b, rng.integers(n)] = True
        elif kind == 2:
            alive[b] = True
        if degenerate:
            shape = rng.integers(0, 5)
            if shape == 1:
                p[b] = p[b, 0]                       # all robots on one point
            elif shape == 2:
                p[b, :, rng.integers(2)] = p[b, 0, 0]  # zero variance on one axis
            elif shape == 3 and n > 1:
                p[b, 1] = p[b, 0]                    # a coincident pair
    garbage = 1e3 * scale * rng.normal(size=(B, n, 2))
    return np.where(alive[:, :, None], p, garbage), alive


def env_points(rng, p, alive, scale, degenerate=True):
    """One centre/target per env, (B, 2); in some envs exactly on an alive robot."""
    B = p.shape[0]
    c = rng.uniform(-scale, scale, (B, 2))
    if degenerate:
        for b in range(B):
            idx = np.flatnonzero(alive[b])
            if idx.size and rng.random() < 0.4:
                c[b] = p[b, rng.choice(idx)]
    return c


def make_task(kind, rng, B, scale, p, alive, per_env, degenerate=True, gain=1.0):
    """(batched task, single task of env b) for one kind."""
    cls = CLASSES[kind]
    if kind in ("Circle", "Perimeter"):
        key = "center" if kind == "Circle" else "target"
        pts = env_points(rng, p, alive, scale, degenerate)
        if not per_env:
            pts = np.broadcast_to(pts[0], (B, 2))
        task = cls(gain=gain, **{key: pts if per_env else pts[0]})
        singles = [cls(gain=gain, **{key: pts[b]}) for b in range(B)]
        return task, singles.__getitem__
    task = cls(gain=gain)
    return task, lambda b: task


def make_sigma(kind, rng, B, n, scale, form):
    """(sigma_d as passed to the batch, F (B, m) the per-env values it stands for)."""
    k = PER_ROBOT.get(kind)
    m = n * k if k else M_AGG[kind]
    if kind in ("Variance", "AxisVariance", "Circle"):
        hi = scale**2
    else:
        hi = scale * (n if kind == "Perimeter" else 1)
    F = rng.uniform(0.0 if kind in SCALAR_OK or kind == "AxisVariance" else -hi, hi, (B, m))
    if form == "scalar" and kind in SCALAR_OK:
        F[:] = F[0, 0]
        return float(F[0, 0]), F
    if form == "per_env":
        if k == 2 and rng.random() < 0.5:
            return F.reshape(B, n, 2), F
        return F, F
    F[:] = F[0]
    if k == 2 and rng.random() < 0.5:
        return F[0].reshape(n, 2), F
    return F[0].copy(), F


def pick(kind, row, a):
    """Env row ``row`` (m slots) restricted to the existing rows of alive mask ``a``."""
    k = PER_ROBOT.get(kind)
    return row if k is None else row.reshape(a.size, k)[a].ravel()


def check_dead_and_finite(B_out, alive, vel=None, nv=None, v=None):
    assert np.isfinite(B_out).all()
    if vel is not None:
        assert np.all(vel[~alive] == 0.0), "dead robots must get zero velocity"
    if nv is not None:
        assert np.array_equal(nv[~alive], v[~alive]), "dead robots' entries must pass through"


FORMS = st.sampled_from(["shared", "per_env", "scalar"])


# ------------------------------------------------------------------------------------------------
# 1. every task: value, error, velocity, null_project, env by env
# ------------------------------------------------------------------------------------------------
@PROPS
@given(kind=st.sampled_from(KINDS), seed=SEEDS, B=BS, n=NS, scale=SCALES, form=FORMS,
       per_env=st.booleans(), degenerate=st.booleans(), with_dot=st.booleans())
def test_task_batch_matches_single(kind, seed, B, n, scale, form, per_env, degenerate, with_dot):
    rng = np.random.default_rng(seed)
    p, alive = make_batch(rng, B, n, scale, degenerate)
    task, single = make_task(kind, rng, B, scale, p, alive, per_env, degenerate)
    sd, F = make_sigma(kind, rng, B, n, scale, form)
    sdd, Fd = make_sigma(kind, rng, B, n, scale, form) if with_dot else (None, None)
    v = rng.normal(size=(B, n, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division by zero, no NaN from dead or empty envs
        val = task.value(p, alive=alive)
        err = task.error(p, sd, alive=alive)
        vel = task.velocity(p, sd, sdd, alive=alive)
        nv = task.null_project(p, v, alive=alive)
    m = F.shape[1]
    assert val.shape == err.shape == (B, m) and vel.shape == nv.shape == (B, n, 2)
    for arr in (val, err, vel, nv):
        assert np.isfinite(arr).all()
    assert np.all(vel[~alive] == 0.0)
    assert np.array_equal(nv[~alive], v[~alive])
    if kind in PER_ROBOT:  # a dead robot's rows do not exist: value and error 0
        dead_rows = ~np.repeat(alive, PER_ROBOT[kind], axis=1)
        assert np.all(val[dead_rows] == 0.0) and np.all(err[dead_rows] == 0.0)
    for b in range(B):
        a = alive[b]
        if not a.any():
            assert np.all(err[b] == 0.0) and np.all(vel[b] == 0.0)
            continue
        t, pb = single(b), p[b][a]
        sdb = pick(kind, F[b], a)
        sddb = None if sdd is None else pick(kind, Fd[b], a)
        close(pick(kind, val[b], a), t.value(pb), f"value env {b}")
        close(pick(kind, err[b], a), t.error(pb, sdb), f"error env {b}")
        close(vel[b][a], t.velocity(pb, sdb, sddb), f"velocity env {b}")
        close(nv[b][a], t.null_project(pb, v[b][a]), f"null_project env {b}")


@FEW
@given(kind=st.sampled_from(KINDS), seed=SEEDS, B=BS, n=NS, scale=SCALES)
def test_alive_none_and_single_env_batch(kind, seed, B, n, scale):
    # alive=None is every robot; a batch of one is the single call
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (B, n, 2))
    task, single = make_task(kind, rng, B, scale, p, np.ones((B, n), bool), per_env=False)
    sd, F = make_sigma(kind, rng, B, n, scale, "shared")
    full = np.ones((B, n), dtype=bool)
    np.testing.assert_array_equal(task.velocity(p, sd), task.velocity(p, sd, alive=full))
    close(task.velocity(p[:1], sd)[0], single(0).velocity(p[0], F[0]))


@FEW
@given(kind=st.sampled_from(KINDS), seed=SEEDS, B=BS, n=NS, scale=SCALES)
def test_matrix_gain_batch(kind, seed, B, n, scale):
    # a matrix gain over the batch's row slots, every robot alive
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (B, n, 2))
    alive = np.ones((B, n), dtype=bool)
    m = n * PER_ROBOT[kind] if kind in PER_ROBOT else M_AGG[kind]
    G = spd(rng, m)
    task, single = make_task(kind, rng, B, scale, p, alive, per_env=True, gain=G)
    sd, F = make_sigma(kind, rng, B, n, scale, "per_env")
    vel = task.velocity(p, sd, alive=alive)
    for b in range(B):
        close(vel[b], single(b).velocity(p[b], F[b]), f"env {b}")
    with pytest.raises(InvalidInput, match="gain:"):
        type(task)(gain=spd(rng, m + 1), **({"center": (0.0, 0.0)} if kind == "Circle" else {})
                   ).velocity(p, sd, alive=alive)


# ------------------------------------------------------------------------------------------------
# 2. finite differences: the batched value's directional derivative is J_b dp, and the batched
#    null projection annihilates it where the task is not damped
# ------------------------------------------------------------------------------------------------
@PROPS
@given(kind=st.sampled_from(KINDS), seed=SEEDS, B=BS, n=NS, scale=st.floats(0.5, 5.0))
def test_batched_value_directional_derivative(kind, seed, B, n, scale):
    rng = np.random.default_rng(seed)
    alive = rng.random((B, n)) < 0.7
    alive[0] = True
    pts = rng.uniform(-0.3 * scale, 0.3 * scale, (B, 2))
    if kind == "Perimeter":  # a stable angle order around the target
        p = np.stack([polygon_positions(rng, n, scale, target=pts[b]) for b in range(B)])
    else:
        p = rng.uniform(-scale, scale, (B, n, 2))
    p = np.where(alive[:, :, None], p, 1e3 * rng.normal(size=p.shape))
    task = CLASSES[kind](**({"center": pts} if kind == "Circle" else
                            {"target": pts} if kind == "Perimeter" else {}))
    h = 1e-6 * scale
    dp = rng.normal(size=(B, n, 2))
    Nv = task.null_project(p, rng.normal(size=(B, n, 2)), alive=alive)
    for direction, in_null in ((dp, False), (Nv, True)):
        dv = (task.value(p + h * direction, alive=alive)
              - task.value(p - h * direction, alive=alive)) / (2 * h)
        for b in range(B):
            a = alive[b]
            if not a.any():
                assert np.all(dv[b] == 0.0)
                continue
            t = CLASSES[kind](**({"center": pts[b]} if kind == "Circle" else
                                 {"target": pts[b]} if kind == "Perimeter" else {}))
            J = t.jacobian(p[b][a])
            Jd = J @ direction[b][a].ravel()
            np.testing.assert_allclose(pick(kind, dv[b], a), Jd, rtol=1e-5, atol=1e-5 * scale)
            if in_null and min_nonzero_sv(J) > 2 * task.damping_eps:
                np.testing.assert_allclose(Jd, 0.0, atol=1e-9 * scale)


# ------------------------------------------------------------------------------------------------
# 3. compositions
# ------------------------------------------------------------------------------------------------
def make_stack(rng, kinds, B, n, scale, p, alive, per_env, form, with_dot):
    """(batched stack, single stack of env b) for the given kinds."""
    levels = []
    for kind in kinds:
        task, single = make_task(kind, rng, B, scale, p, alive, per_env)
        sd, F = make_sigma(kind, rng, B, n, scale, form)
        sdd, Fd = make_sigma(kind, rng, B, n, scale, form) if with_dot else (None, None)
        levels.append((kind, task, single, sd, F, sdd, Fd))

    def batched():
        return [(t, sd) if sdd is None else (t, sd, sdd) for _, t, _, sd, _, sdd, _ in levels]

    def single(b):
        a = alive[b]
        out = []
        for kind, _, sg, _, F, sdd, Fd in levels:
            entry = (sg(b), pick(kind, F[b], a))
            out.append(entry if sdd is None else entry + (pick(kind, Fd[b], a),))
        return out

    return batched(), single, [lv[0] for lv in levels]


STACKS = st.lists(st.sampled_from(KINDS), min_size=1, max_size=3)


@PROPS
@given(kinds=STACKS, seed=SEEDS, B=BS, n=NS, scale=SCALES, per_env=st.booleans(),
       form=FORMS, degenerate=st.booleans(), with_dot=st.booleans())
def test_compose_and_terms_match_single(kinds, seed, B, n, scale, per_env, form, degenerate,
                                        with_dot):
    rng = np.random.default_rng(seed)
    p, alive = make_batch(rng, B, n, scale, degenerate)
    stack, single, names = make_stack(rng, kinds, B, n, scale, p, alive, per_env, form, with_dot)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        v = compose(p, stack, alive=alive)
        terms = compose_terms(p, stack, alive=alive)
    assert v.shape == (B, n, 2) and np.isfinite(v).all()
    assert np.all(v[~alive] == 0.0)
    close(terms.velocity, v, "contributions sum to compose")
    close(np.sum([t.contribution for t in terms.levels], axis=0), v)
    np.testing.assert_array_equal(combine(p, stack, "nsb", alive=alive), v)
    for b in range(B):
        a = alive[b]
        if not a.any():
            assert np.all(v[b] == 0.0)
            continue
        sb = single(b)
        close(v[b][a], compose(p[b][a], sb), f"compose env {b}")
        ref = compose_terms(p[b][a], sb)
        for name, got, want in zip(names, terms.levels, ref.levels, strict=True):
            close(pick(name, got.sigma[b], a), want.sigma, f"{name} sigma env {b}")
            close(pick(name, got.error[b], a), want.error, f"{name} error env {b}")
            close(got.velocity[b][a], want.velocity, f"{name} velocity env {b}")
            close(got.contribution[b][a], want.contribution, f"{name} contribution env {b}")
            assert np.all(got.contribution[b][~a] == 0.0)


@PROPS
@given(kinds=STACKS, seed=SEEDS, B=BS, n=NS, scale=SCALES, per_env=st.booleans(),
       form=FORMS, degenerate=st.booleans(), tol=st.floats(1e-3, 1.0))
def test_layered_matches_single(kinds, seed, B, n, scale, per_env, form, degenerate, tol):
    rng = np.random.default_rng(seed)
    p, alive = make_batch(rng, B, n, scale, degenerate)
    stack, single, _ = make_stack(rng, kinds, B, n, scale, p, alive, per_env, form, False)
    v = layered(p, stack, tolerance=tol, alive=alive)
    assert v.shape == (B, n, 2) and np.isfinite(v).all() and np.all(v[~alive] == 0.0)
    np.testing.assert_array_equal(combine(p, stack, "layered", tolerance=tol, alive=alive), v)
    for b in range(B):
        a = alive[b]
        if a.any():
            close(v[b][a], layered(p[b][a], single(b), tolerance=tol), f"layered env {b}")


@PROPS
@given(kinds=STACKS, seed=SEEDS, B=BS, n=NS, scale=SCALES, per_env=st.booleans(),
       form=FORMS, degenerate=st.booleans(), saturated=st.booleans())
def test_motor_schema_matches_single(kinds, seed, B, n, scale, per_env, form, degenerate,
                                     saturated):
    rng = np.random.default_rng(seed)
    p, alive = make_batch(rng, B, n, scale, degenerate)
    stack, single, _ = make_stack(rng, kinds, B, n, scale, p, alive, per_env, form, False)
    w = rng.uniform(0.1, 2.0, len(kinds))
    vmax = float(rng.uniform(0.05, 2.0)) if saturated else None
    v = motor_schema(p, stack, weights=w, max_speed=vmax, alive=alive)
    assert v.shape == (B, n, 2) and np.isfinite(v).all() and np.all(v[~alive] == 0.0)
    np.testing.assert_array_equal(
        combine(p, stack, "motor_schema", weights=w, max_speed=vmax, alive=alive), v)
    for b in range(B):
        a = alive[b]
        if a.any():
            close(v[b][a], motor_schema(p[b][a], single(b), weights=w, max_speed=vmax),
                  f"motor schema env {b}")


@FEW
@given(method=st.sampled_from(METHODS), seed=SEEDS, B=BS, n=NS)
def test_all_dead_batch_is_zero(method, seed, B, n):
    rng = np.random.default_rng(seed)
    p = 1e3 * rng.normal(size=(B, n, 2))
    alive = np.zeros((B, n), dtype=bool)
    stack = [(Circle(center=rng.normal(size=(B, 2))), 0.5), (Perimeter(), 1.0),
             (RigidFormation(), np.zeros((n, 2))), (Barycenter(), [1.0, 2.0]),
             (AxisVariance(), [0.3, 0.2]), (Variance(), 0.1), (MoveToGoal(), np.ones((B, n, 2)))]
    with warnings.catch_warnings(), np.errstate(all="raise"):
        warnings.simplefilter("error")
        v = combine(p, stack, method, alive=alive)
        terms = compose_terms(p, stack, alive=alive)
    assert np.array_equal(v, np.zeros((B, n, 2)))
    for t in terms.levels:
        assert np.all(t.error == 0.0) and np.all(t.contribution == 0.0)
        assert np.isfinite(t.sigma).all()


def test_states_hook_records_batched_states():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(4, 5, 2))
    alive = rng.random((4, 5)) < 0.8
    tasks = [Barycenter(), AxisVariance(), Circle(center=rng.normal(size=(4, 2)))]
    states = {}
    compose(p, [(tasks[0], [0.0, 0.0]), (tasks[1], [1.0, 1.0]), (tasks[2], 0.5)], alive=alive,
            _states=states)
    assert set(states) == {id(t) for t in tasks}
    for s in states.values():
        assert (s.B, s.n) == (4, 5) and np.array_equal(s.alive, alive)


# ------------------------------------------------------------------------------------------------
# 4. saturation
# ------------------------------------------------------------------------------------------------
@PROPS
@given(seed=SEEDS, B=BS, n=NS, mode=st.sampled_from(["per_robot", "uniform"]),
       vform=st.sampled_from(["scalar", "per_robot", "per_env_robot", "none", "inf"]))
def test_saturate_batch_matches_single(seed, B, n, mode, vform):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(B, n, 2)) * rng.uniform(0.01, 3.0)
    alive = rng.random((B, n)) < 0.7
    alive[rng.integers(B)] = False
    if mode == "uniform" and vform in ("per_robot", "per_env_robot"):
        vform = "scalar"
    vmax = {"scalar": float(rng.uniform(0.0, 2.0)), "per_robot": rng.uniform(0.0, 2.0, n),
            "per_env_robot": rng.uniform(0.0, 2.0, (B, n)), "none": None, "inf": np.inf}[vform]
    out = saturate(v, vmax, mode, alive=alive)
    assert out.shape == v.shape
    np.testing.assert_array_equal(out[~alive], v[~alive])
    for b in range(B):
        a = alive[b]
        if not a.any():
            continue
        vb = vmax[a] if vform == "per_robot" else vmax[b][a] if vform == "per_env_robot" else vmax
        close(out[b][a], saturate(v[b][a], vb, mode), f"env {b}")


def test_saturate_uniform_scales_each_env_by_its_own_factor():
    v = np.array([[[3.0, 4.0], [0.0, 1.0]], [[0.3, 0.4], [0.0, 0.1]], [[6.0, 8.0], [100.0, 0.0]]])
    alive = np.array([[True, True], [True, True], [True, False]])
    out = saturate(v, 1.0, "uniform", alive=alive)
    np.testing.assert_allclose(out[0], v[0] / 5.0)
    np.testing.assert_array_equal(out[1], v[1])             # below the limit: unchanged
    np.testing.assert_allclose(out[2, 0], v[2, 0] / 10.0)   # the dead robot sets no factor
    np.testing.assert_array_equal(out[2, 1], v[2, 1])


# ------------------------------------------------------------------------------------------------
# 5. per-env points and bad inputs
# ------------------------------------------------------------------------------------------------
def test_per_env_points_and_the_single_path():
    c = Circle(center=np.zeros((3, 2)))
    assert c.center.shape == (3, 2)
    with pytest.raises(InvalidInput, match="center: 3 per-env points"):
        c.value(np.zeros((4, 2)))
    with pytest.raises(InvalidInput, match="center: 3 per-env points"):
        compose(np.zeros((3, 2)), [(c, 0.5)])
    with pytest.raises(InvalidInput, match="target: 2 per-env points"):
        Perimeter(target=np.ones((2, 2))).value(np.zeros((2, 2)))
    with pytest.raises(InvalidInput, match=r"center: .*B = 2"):
        c.value(np.zeros((2, 4, 2)))
    c.center = (1.0, 2.0)  # back to one shared point: the single path works again
    np.testing.assert_array_equal(c.value(np.zeros((2, 2))), [2.5, 2.5])
    np.testing.assert_array_equal(c.value(np.zeros((3, 2, 2))), np.full((3, 2), 2.5))


B3, N3 = 3, 4
P = np.arange(B3 * N3 * 2, dtype=float).reshape(B3, N3, 2) / 7.0
A = np.ones((B3, N3), dtype=bool)
P_NAN = P.copy()
P_NAN[1, 2, 0] = np.nan
A_DEAD_NAN = A.copy()
A_DEAD_NAN[1, 2] = False  # NaN in a dead slot is still refused

BAD_INPUTS = [
    (lambda: Barycenter().value(np.ones((3, 4, 3))), "p:"),
    (lambda: Barycenter().value(np.ones((0, 4, 2))), "p:"),
    (lambda: Barycenter().value(np.ones((3, 0, 2))), "p:"),
    (lambda: Variance().velocity(P_NAN, 1.0, alive=A_DEAD_NAN), "p: contains NaN"),
    (lambda: Barycenter().value(P, alive=np.ones((B3, N3 + 1), bool)), "alive:"),
    (lambda: Barycenter().value(P, alive=np.ones((B3, N3), int)), "alive:"),
    (lambda: compose(P, [(Barycenter(), [0.0, 0.0])], alive=np.ones(N3, bool)), "alive:"),
    (lambda: compose(P[0], [(Barycenter(), [0.0, 0.0])], alive=A[0]), "alive:"),
    (lambda: saturate(P[0], 1.0, alive=A[0]), "alive:"),
    (lambda: Barycenter().error(P, np.zeros((B3 + 1, 2)), alive=A), "sigma_d:"),
    (lambda: Barycenter().error(P, [0.0, 0.0, 0.0]), "sigma_d:"),
    (lambda: Barycenter().velocity(P, 1.0), "sigma_d:"),
    (lambda: Variance().velocity(P, [np.nan]), "sigma_d:"),
    (lambda: RigidFormation().velocity(P, np.zeros((N3 + 1, 2))), "sigma_d:"),
    (lambda: Circle().velocity(P, np.zeros((B3, N3 + 1))), "sigma_d:"),
    (lambda: Circle().velocity(P, 0.5, np.zeros(N3 - 1)), "sigma_d_dot:"),
    (lambda: Barycenter().null_project(P, np.zeros((B3, N3 - 1, 2))), "v:"),
    (lambda: Barycenter().null_project(P, np.full((B3, N3, 2), np.inf)), "v:"),
    (lambda: compose(P, [(Variance(), np.ones(3))]), "sigma_d:"),
    (lambda: layered(np.ones((3, 4, 5)), [(Variance(), 1.0)]), "p:"),
    (lambda: motor_schema(P, [(Variance(), 1.0)], weights=[1.0, 2.0]), "weights:"),
    (lambda: saturate(np.ones((2, 3, 3)), 1.0), "v:"),
    (lambda: saturate(P, np.ones(N3 + 1)), "max_speed:"),
    (lambda: saturate(P, np.ones(N3), "uniform"), "max_speed:"),
    (lambda: saturate(P, -1.0), "max_speed:"),
    (lambda: saturate(P, 1.0, "both"), "mode:"),
    (lambda: Circle(center=np.zeros((2, 2))).value(P), "center:"),
    (lambda: Barycenter(gain=np.eye(3)).velocity(P, [0.0, 0.0]), "gain:"),
]


@pytest.mark.parametrize(("call", "match"), BAD_INPUTS)
def test_bad_batch_inputs(call, match):
    with pytest.raises(InvalidInput, match=match):
        call()


@pytest.mark.parametrize("bad", [np.zeros((2, 3)), np.zeros((2, 2, 2)), [[0.0, np.nan]], [1.0]])
def test_point_setters_validate(bad):
    with pytest.raises(TaskDefinitionError, match="center:"):
        Circle(center=bad)
    with pytest.raises(TaskDefinitionError, match="target:"):
        Perimeter(target=bad)


# ------------------------------------------------------------------------------------------------
# 6. with the obstacle task, once it has grown its batched hooks
# ------------------------------------------------------------------------------------------------
@pytest.mark.skipif(ObstacleAvoidance._prepare_b is Task._prepare_b,
                    reason="ObstacleAvoidance has no batched hooks yet")
@FEW
@given(seed=SEEDS, B=BS, n=st.integers(2, 9), method=st.sampled_from(METHODS),
       braking=st.booleans())
def test_obstacle_stack_matches_single(seed, B, n, method, braking):
    rng = np.random.default_rng(seed)
    p, alive = make_batch(rng, B, n, 1.0, degenerate=False)
    obs = ObstacleAvoidance(points=rng.uniform(-1, 1, (3, 2)), safe_distance=0.2,
                            activation_range=0.5, braking=braking)
    stack = [(obs, None), (Barycenter(), [0.1, 0.2]), (AxisVariance(), [0.3, 0.2])]
    v = combine(p, stack, method, alive=alive)
    assert np.all(v[~alive] == 0.0)
    for b in range(B):
        a = alive[b]
        if a.any():
            close(v[b][a], combine(p[b][a], stack, method), f"{method} env {b}")


# ------------------------------------------------------------------------------------------------
# 7. the batched barycenter adds the robots in the single path's order (bit for bit): what keeps
#    coincident-robot configurations, whose deviations are pure rounding, equal to 1e-12
# ------------------------------------------------------------------------------------------------
@FEW
@given(seed=SEEDS, B=st.sampled_from([1, 2, 3, 17, 70]), n=st.integers(1, 40))
def test_batched_barycenter_is_bit_exact(seed, B, n):
    from nsb_gym.controllers.tasks import _Batch, _zmean

    rng = np.random.default_rng(seed)
    p = rng.normal(size=(B, n, 2)) * 10.0 ** rng.uniform(-6, 6, (B, n, 2))
    alive = rng.random((B, n)) < 0.8
    g = _Batch(p, alive)
    mean = g.mean.view(np.float64).reshape(B, 2)
    d = g.d.view(np.float64).reshape(B, n, 2)
    for b in range(B):
        a = alive[b]
        if a.any():
            c = _zmean(np.ascontiguousarray(p[b][a]))
            assert mean[b].tolist() == [c.real, c.imag]
            np.testing.assert_array_equal(d[b][a], p[b][a] - [c.real, c.imag])
        assert np.all(d[b][~a] == 0.0)


def test_alive_with_a_single_configuration_is_an_error():
    """A mask with one (n, 2) configuration is refused everywhere (it was ignored by the task
    methods, silently using every robot)."""
    from nsb_gym.controllers import ObstacleAvoidance

    p = np.random.default_rng(0).normal(size=(4, 2))
    m = np.array([True, False, True, True])
    calls = [lambda: Barycenter().value(p, alive=m), lambda: Barycenter().error(p, [0, 0], alive=m),
             lambda: Barycenter().velocity(p, [0, 0], alive=m),
             lambda: Barycenter().null_project(p, np.zeros((4, 2)), alive=m),
             lambda: ObstacleAvoidance().closest(p, alive=m),
             lambda: ObstacleAvoidance(points=[[0, 0]]).active(p, alive=m)]
    for call in calls:
        with pytest.raises(InvalidInput, match="alive: applies to a batch"):
            call()


def test_batched_desired_values_take_only_the_documented_shapes():
    """(m,), (B, m), (m/2, 2), (B, m/2, 2) and (if allowed) a scalar; an (n, 2) array for an
    n-row task is not reread as (B, n)."""
    p = np.random.default_rng(1).normal(size=(2, 4, 2))
    with pytest.raises(InvalidInput, match="sigma_d"):
        Circle().velocity(p, np.ones((4, 2)))
    for sd in (np.ones(8), np.ones((2, 8)), np.ones((4, 2)), np.ones((2, 4, 2))):
        RigidFormation().velocity(p, sd)
    with pytest.raises(InvalidInput, match="sigma_d"):
        RigidFormation().velocity(p, np.ones((8, 2)))
