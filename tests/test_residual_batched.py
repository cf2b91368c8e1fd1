"""Residual NSB on batches: the batched null-space projector
(``nsb_gym.controllers.projection.BatchNullProjector``), ``ResidualNSBVector`` over the native
batched env and ``BatchedVecEnv`` with residuals, each against the single-env path.

The reference everywhere is the single path: env b of a batch against ``projector_from_parts``
of env b's alive robots, env i of ``ResidualNSBVector(VectorEnv(num_envs=B))`` against
``ResidualNSB(GymEnv())`` seeded s + i with the same residuals, autoreset against Gymnasium's
``SyncVectorEnv`` of single wrapped envs, ``BatchedVecEnv`` against SB3's ``DummyVecEnv``.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.vector import AutoresetMode, SyncVectorEnv  # noqa: E402

import nsb_gym  # noqa: E402,F401  (registers the Gymnasium ids)
from nsb_gym.controllers import (  # noqa: E402
    AxisVariance,
    Barycenter,
    Circle,
    MoveToGoal,
    ObstacleAvoidance,
    Perimeter,
    RigidFormation,
    Task,
    Variance,
)
from nsb_gym.controllers.projection import (  # noqa: E402
    augmented_jacobian,
    batch_null_projector,
    batch_projector_from_parts,
    batch_task_parts,
    projector_from_parts,
    task_parts,
)
from nsb_gym.envs.registry import MISSIONS, load  # noqa: E402
from nsb_gym.wrappers.residual import ResidualNSB, ResidualNSBVector  # noqa: E402

TOL = 1e-9
GRID = 0.05  # m: robots on a grid (coincident robots, mutual pairs, robots on obstacles)
KINDS = ["Barycenter", "Variance", "AxisVariance", "RigidFormation", "Circle", "Perimeter",
         "MoveToGoal", "PointObstacle", "SegmentObstacle", "Obstacle", "Obstacle1"]
INFO_KEYS = ("expert_action", "residual", "applied_action", "null_violation",
             "projection_broken", "saturated", "n_projection_broken")


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def _tasks(kinds, rng, spread):
    pts = rng.integers(0, spread + 1, (2, 2)) * GRID
    y = int(rng.integers(0, spread + 1)) * GRID
    x0, x1 = sorted(rng.choice(spread + 1, 2, replace=False) * GRID)
    segs = np.array([[[x0, y], [x1, y]], [[y, x0], [y, x1]]])
    c = rng.integers(0, spread + 1, 2) * GRID
    kw = dict(safe_distance=0.1, activation_range=0.2)
    out = []
    for k in kinds:
        if k == "Circle":
            out.append(Circle(center=c))
        elif k == "Perimeter":
            out.append(Perimeter(target=c))
        elif k == "PointObstacle":
            out.append(ObstacleAvoidance(points=pts, **kw))
        elif k == "SegmentObstacle":
            out.append(ObstacleAvoidance(segments=segs, **kw))
        elif k == "Obstacle":
            out.append(ObstacleAvoidance(points=pts, segments=segs, **kw))
        elif k == "Obstacle1":  # each robot's second closest obstacle
            out.append(ObstacleAvoidance(points=pts, segments=segs, rank=1, **kw))
        else:
            out.append({"Barycenter": Barycenter, "Variance": Variance,
                        "AxisVariance": AxisVariance, "RigidFormation": RigidFormation,
                        "MoveToGoal": MoveToGoal}[k]())
    return out


def _scene(seed, n_max=12):
    """(p (B, n, 2), alive (B, n), tasks, v (B, n, 2)) on the 5 cm grid, some robots lost."""
    rng = np.random.default_rng(seed)
    B, n = int(rng.integers(1, 6)), int(rng.integers(1, n_max))
    spread = int(rng.choice([4, 10, 30]))
    kinds = list(rng.choice(KINDS, size=int(rng.integers(0, 5)), replace=False))
    tasks = _tasks(kinds, rng, spread)
    p = (rng.integers(0, spread + 1, (B, n, 2)) * GRID).astype(float)
    if n >= 2 and rng.random() < 0.5:
        p[:, 1] = p[:, 0]  # coincident robots: zero rows
    alive = rng.random((B, n)) < 0.8
    alive[0] = True
    if B > 2:
        alive[-1] = False  # an env with no robot
    return p, alive, tasks, rng.normal(size=(B, n, 2))


def _single(p_b, tasks, v_b):
    """(N_A v, violation) of the single path for the tasks active at p_b (n_alive, 2)."""
    parts = [pt for pt in task_parts(p_b, tasks) if pt[0] == "basis" or pt[1][3] > 0]
    if not parts:
        return v_b, 0.0
    proj = projector_from_parts(p_b.shape[0], parts)
    return proj.project(v_b), proj.violation(v_b)


def _check_against_single(p, alive, tasks, v, proj):
    out, viol = proj.project(v), proj.violation(v)
    assert out.shape == v.shape and viol.shape == (v.shape[0],)
    for b in range(v.shape[0]):
        a = alive[b]
        np.testing.assert_array_equal(out[b, ~a], v[b, ~a])  # lost robots pass through
        if not a.any():
            np.testing.assert_array_equal(out[b], v[b])
            assert viol[b] == 0.0
            continue
        ref, rv = _single(p[b][a], tasks, v[b, a])
        np.testing.assert_allclose(out[b, a], ref, rtol=0, atol=TOL, err_msg=f"env {b}")
        assert abs(viol[b] - rv) <= TOL * max(1.0, rv), (b, viol[b], rv)
    return out


# ------------------------------------------------------------------------------------------------
# 1. the batched projector
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("per_env", [False, True])
def test_batch_projector_equals_the_single_projector_per_env(per_env):
    for seed in range(250):
        p, alive, tasks, v = _scene(seed)
        proj = batch_null_projector(p, alive, tasks, per_env=per_env)
        assert proj.per_env == per_env
        assert batch_null_projector(p, alive, tasks).per_env == (p.shape[0] == 1)
        out = _check_against_single(p, alive, tasks, v, proj)
        # in the protected null space: J_A (N_A v) = 0 for the exact Jacobians (cross terms too)
        for b in range(p.shape[0]):
            a = alive[b]
            if a.any() and tasks:
                J = augmented_jacobian(p[b][a], tasks).toarray()
                if J.shape[0]:
                    assert np.abs(J @ out[b, a].reshape(-1)).max() <= 10 * TOL


def test_batch_projector_mask_selects_tasks_per_env():
    rng = np.random.default_rng(3)
    B, n = 4, 7
    p = (rng.integers(0, 8, (B, n, 2)) * GRID).astype(float)
    alive = np.ones((B, n), dtype=bool)
    alive[2, 3] = False
    tasks = [ObstacleAvoidance(safe_distance=0.1, activation_range=0.2), Barycenter(),
             Circle(center=(0.2, 0.2)), AxisVariance()]
    mask = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [1, 0, 1, 0], [0, 0, 0, 0]], dtype=bool)
    parts = batch_task_parts(p, alive, tasks)
    v = rng.normal(size=(B, n, 2))
    proj = batch_projector_from_parts(alive, parts, mask)
    out = proj.project(v)
    for b in range(B):
        a = alive[b]
        chosen = [t for t, on in zip(tasks, mask[b], strict=True) if on]
        ref, rv = _single(p[b][a], chosen, v[b, a])
        np.testing.assert_allclose(out[b, a], ref, atol=TOL)
        assert abs(proj.violation(v)[b] - rv) <= TOL
    np.testing.assert_array_equal(out[3], v[3])  # nothing protected: identity
    assert not proj.on[3] and proj.on[:3].all()


def test_batch_projector_rank_regressions_and_redundant_rows():
    # the single path's rank regressions (test_projection), as envs of one batch
    cases = [
        # circle row (1, 0) and an obstacle row at 1e-5 rad from it: both kept
        (np.array([[1.0, 0.0]]), [Circle(center=(0.0, 0.0)),
                                  ObstacleAvoidance(points=[[1.1, 1e-6]], safe_distance=0.5,
                                                    avoid_robots=False)]),
        (np.array([[1e-7, 0.0]]), [Circle(center=(0.0, 0.0))]),  # a 1e-7 m circle row: kept
    ]
    p3 = np.array([[0.95, 0.9], [0.1, 0.3], [0.45, 1.05]])  # variance row = sum of circle rows
    cases.append((p3, [Circle(center=p3.mean(axis=0)), Variance()]))
    for p_b, tasks in cases:
        n = p_b.shape[0]
        p = np.stack([p_b, p_b + 0.5])  # the same geometry translated in a second env
        alive = np.ones((2, n), dtype=bool)
        v = np.random.default_rng(0).normal(size=(2, n, 2))
        # the second env's circle is not translated: only check env 0 against the single path
        proj = batch_null_projector(p, alive, tasks)
        ref, _ = _single(p_b, tasks, v[0])
        np.testing.assert_allclose(proj.project(v)[0], ref, atol=1e-10)
        J = augmented_jacobian(p_b, tasks).toarray()
        assert np.abs(J @ proj.project(v)[0].reshape(-1)).max() <= 1e-12


def test_batch_projector_paths():
    rng = np.random.default_rng(5)
    # crowded robots with two obstacle levels: many robot-robot rows (the batched SVD) beside
    # envs with at most two coupled rows (the closed form)
    B, n = 6, 8
    p = rng.uniform(0, 0.5, (B, n, 2))
    p[:3] = rng.uniform(0, 3.0, (3, n, 2))  # spread out: few robot rows
    alive = rng.random((B, n)) < 0.9
    tasks = [ObstacleAvoidance(safe_distance=0.1, activation_range=0.3, rank=k) for k in (0, 1)]
    tasks += [Barycenter(), Circle(center=(0.25, 0.25))]
    v = rng.normal(size=(B, n, 2))
    proj = batch_null_projector(p, alive, tasks)
    assert proj._pn.max() > 2 and proj._pn.min() <= 2  # both branches in one batch
    _check_against_single(p, alive, tasks, v, proj)
    # the mutual pair's two rows are one row: kept once
    pair = np.array([[[0.0, 0.0], [0.08, 0.0], [2.0, 2.0]]])
    proj = batch_null_projector(pair, None, [ObstacleAvoidance(safe_distance=0.1)], per_env=False)
    assert proj._pn.tolist() == [1]
    _check_against_single(pair, np.ones((1, 3), bool), [ObstacleAvoidance(safe_distance=0.1)],
                          rng.normal(size=(1, 3, 2)), proj)
    # the translations (rigid formation) with rows inside them, and move-to-goal (nothing left)
    for extra in ([RigidFormation()], [RigidFormation(), Barycenter()], [MoveToGoal()]):
        t = tasks[:1] + extra + [Circle(center=(0.25, 0.25))]
        _check_against_single(p, alive, t, v, batch_null_projector(p, alive, t))
    # above 16 robot slots: every env through the single (structured) projector
    pb = rng.uniform(0, 2.0, (2, 20, 2))
    big = batch_null_projector(pb, None, tasks)
    assert big.per_env
    _check_against_single(pb, np.ones((2, 20), bool), tasks, rng.normal(size=(2, 20, 2)), big)


def test_batch_projector_task_of_unknown_rows_goes_env_by_env():
    class Offset(Barycenter):
        """A barycenter task whose Jacobian is overridden: the batch cannot know its rows."""

        def _jacobian(self, s):
            return 2.0 * super()._jacobian(s)

    p, alive, _, v = _scene(11)
    tasks = [Offset(), Circle(center=(0.3, 0.3))]
    proj = batch_null_projector(p, alive, tasks)
    assert proj.per_env
    _check_against_single(p, alive, tasks, v, proj)
    assert isinstance(Offset(), Task)


def test_batch_parts_with_per_env_points():
    # Circle centres and obstacle points per env ((B, 2), (B, k, 2)): each env its own single task
    rng = np.random.default_rng(8)
    B, n = 3, 6
    p = rng.uniform(0, 0.6, (B, n, 2))
    alive = np.ones((B, n), dtype=bool)
    alive[1, 0] = False
    centres, balls = rng.uniform(0, 0.6, (B, 2)), rng.uniform(0, 0.6, (B, 1, 2))
    circle = Circle(center=centres)
    obst = ObstacleAvoidance(safe_distance=0.12, activation_range=0.25)
    obst.set_obstacles(points=balls)
    v = rng.normal(size=(B, n, 2))
    out = batch_null_projector(p, alive, [obst, Barycenter(), circle]).project(v)
    for b in range(B):
        a = alive[b]
        single = [ObstacleAvoidance(points=balls[b], safe_distance=0.12, activation_range=0.25),
                  Barycenter(), Circle(center=centres[b])]
        ref, _ = _single(p[b][a], single, v[b, a])
        np.testing.assert_allclose(out[b, a], ref, atol=TOL)


# ------------------------------------------------------------------------------------------------
# 2. ResidualNSBVector against ResidualNSB, env by env
# ------------------------------------------------------------------------------------------------
def _vector_missions():
    out = [("barycenter_variance", {"variant": "fixed"}),
           ("barycenter_variance", {"variant": "hard"})]
    out += [(m, {}) for m in MISSIONS if m != "barycenter_variance"
            and hasattr(load(m), "VectorEnv")]
    return out


VECTOR = _vector_missions()
_TOL = TOL
#: missions of large arenas: env 1's world offset (its arena's width away) rounds positions at
#: ~1e-14 m, and a float32 observation entry may flip by one unit in its last place (1e-6 at the
#: tens of metres of MANET's and hundreds of the vessels')
_TOL_OF = {"vessel_fleet": 1e-6, "manet": 1e-6}
VECTOR_IDS = [f"{m}-{k.get('variant', 'default')}" for m, k in VECTOR]


def _pair(name, kw, B, **opts):
    mod = load(name)
    vec = ResidualNSBVector(mod.VectorEnv(num_envs=B, **kw), **opts)
    singles = [ResidualNSB(mod.GymEnv(**kw), **opts) for _ in range(B)]
    return vec, singles


@pytest.mark.parametrize("project, saturation", [("null", "robot"), ("null", "uniform"),
                                                 ("null", "project"), ("none", "robot"),
                                                 ("none", "uniform")])
@pytest.mark.parametrize("name, kw", VECTOR, ids=VECTOR_IDS)
def test_vector_env_i_follows_the_single_wrapper_seeded_s_plus_i(name, kw, project, saturation):
    """Same residuals: observations, applied actions, rewards and positions to 1e-9 over 150
    steps (175 for the escort: across its robot loss at 13 s and return at 17 s), no contact."""
    B, seed = 2, 3
    steps = 175 if name == "escort" else 150
    # the vessels sit hundreds of metres from env 1's offset (1.5 km): its offset rounds at
    # ~1e-13 m, and a float32 observation entry may flip by one unit in the last place
    TOL = _TOL_OF.get(name, _TOL)
    vec, singles = _pair(name, kw, B, scale=0.2, project=project, saturation=saturation)
    ov, _ = vec.reset(seed=seed)
    os_ = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    n = vec.core.n_robots
    rng = np.random.default_rng(1)
    lost = 0
    for t in range(steps):
        for i in range(B):
            np.testing.assert_allclose(ov[i], os_[i], rtol=0, atol=TOL, err_msg=f"obs {t} {i}")
        a = rng.uniform(-1, 1, (B, 2 * n)).astype(np.float32)
        before = vec.unwrapped.alive  # the robots in the arena when the command is computed
        ov, rv, tv, trv, iv = vec.step(a)
        os_ = []
        for i, e in enumerate(singles):
            o, r, te, tr, inf = e.step(a[i])
            os_.append(o)
            # the kicker's contacts are its kicks (one robot-ball pair per env: still the same)
            assert (inf["new_contacts"] == 0 or name == "kick_to_goal") and not (te or tr)
            assert abs(rv[i] - r) <= TOL and not (tv[i] or trv[i])
            np.testing.assert_allclose(iv["applied_action"][i], inf["applied_action"], rtol=0,
                                       atol=TOL, err_msg=f"step {t} env {i}")
            np.testing.assert_allclose(iv["expert_action"][i], inf["expert_action"], atol=TOL)
            assert abs(iv["null_violation"][i] - inf["null_violation"]) <= TOL
            assert abs(iv["authority"][i] - inf["authority"]) <= 1e-6
            assert iv["saturated"][i] == inf["saturated"]
            assert iv["projection_broken"][i] == inf["projection_broken"]
            assert iv["n_projection_broken"][i] == inf["n_projection_broken"]
            alive = vec.unwrapped.alive[i]
            np.testing.assert_array_equal(alive, e.unwrapped.alive)
            np.testing.assert_allclose(vec.unwrapped.positions[i][alive], e.unwrapped.positions,
                                       rtol=0, atol=TOL)
            lost += int(not before[i].all())
            if not before[i].all():  # a lost robot commands nothing
                dead = np.repeat(~before[i], 2)
                assert not iv["applied_action"][i][dead].any()
                assert not iv["expert_action"][i][dead].any()
    if name == "escort":
        assert lost >= 2 * 30  # both envs lost their robot for about 4 s


@pytest.mark.parametrize("name, kw", VECTOR, ids=VECTOR_IDS)
def test_zero_residual_reproduces_the_expert_exactly(name, kw):
    B = 3
    mod = load(name)
    res = ResidualNSBVector(mod.VectorEnv(num_envs=B, **kw))
    raw = mod.VectorEnv(num_envs=B, **kw)
    n = res.core.n_robots
    o1, _ = res.reset(seed=4)
    o2, _ = raw.reset(seed=4)
    np.testing.assert_array_equal(o1[:, :-2 * n], o2)
    np.testing.assert_array_equal(o1[:, -2 * n:], raw.expert_action())
    for _ in range(40):
        e = raw.expert_action()
        o1, r1, t1, tr1, i1 = res.step(np.zeros((B, 2 * n), np.float32))
        o2, r2, t2, tr2, _ = raw.step(e)
        np.testing.assert_array_equal(i1["applied_action"].astype(np.float32), e)
        np.testing.assert_array_equal(res.unwrapped.positions, raw.positions)
        np.testing.assert_array_equal(o1[:, :-2 * n], o2)
        np.testing.assert_array_equal(o1[:, -2 * n:], raw.expert_action())
        np.testing.assert_array_equal(r1, r2)
        assert (i1["null_violation"] <= 1e-15).all() and not i1["projection_broken"].any()


def _sync_reference(name, kw, B, mode, **opts):
    mod = load(name)
    return SyncVectorEnv([lambda: ResidualNSB(mod.GymEnv(**kw), **opts) for _ in range(B)],
                         autoreset_mode=mode)


def _compare_infos(iv, ir, keys, B):
    for k in keys:
        has = ir.get("_" + k, np.zeros(B, bool))
        np.testing.assert_array_equal(iv["_" + k], has, err_msg=k)
        for b in np.flatnonzero(has):
            np.testing.assert_allclose(np.asarray(iv[k][b], float), np.asarray(ir[k][b], float),
                                       rtol=0, atol=TOL, err_msg=k)


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset_matches_a_sync_vector_env_of_single_wrappers(mode):
    """Across two episode ends (duration 1 s = 10 steps): observations, rewards, flags and the
    residual info entries (masks included); SAME_STEP also final_obs and final_info."""
    B, kw, opts = 2, dict(duration=1.0, variant="hard"), dict(scale=0.5, saturation="robot")
    mod = load("barycenter_variance")
    vec = ResidualNSBVector(mod.VectorEnv(num_envs=B, autoreset_mode=mode, **kw), **opts)
    ref = _sync_reference("barycenter_variance", kw, B, mode, **opts)
    ov, _ = vec.reset(seed=9)
    orf, _ = ref.reset(seed=9)
    np.testing.assert_allclose(ov, orf, atol=TOL)
    n = vec.core.n_robots
    rng = np.random.default_rng(2)
    ends = 0
    for t in range(24):
        a = rng.uniform(-1, 1, (B, 2 * n)).astype(np.float32)
        ov, rv, tv, trv, iv = vec.step(a)
        orf, rr, tr, trr, ir = ref.step(a)
        np.testing.assert_allclose(ov, orf, rtol=0, atol=TOL, err_msg=f"step {t}")
        np.testing.assert_allclose(rv, rr, atol=TOL)
        np.testing.assert_array_equal(tv, tr)
        np.testing.assert_array_equal(trv, trr)
        _compare_infos(iv, ir, INFO_KEYS, B)
        if mode == AutoresetMode.SAME_STEP and trv.any():
            ends += 1
            done = trv | tv
            np.testing.assert_array_equal(iv["_final_obs"], done)
            for b in np.flatnonzero(done):
                np.testing.assert_allclose(iv["final_obs"][b], ir["final_obs"][b], atol=TOL)
                fin = ir["final_info"]
                for k in INFO_KEYS:
                    np.testing.assert_allclose(np.asarray(iv["final_info"][k][b], float),
                                               np.asarray(fin[k][b], float), atol=TOL)
        elif mode == AutoresetMode.NEXT_STEP and not iv["_applied_action"].all():
            ends += 1  # the reset step: the residual entries are masked out
            assert (iv["n_projection_broken"][~iv["_applied_action"]] == 0).all()
    assert ends == 2


def test_info_entries_spaces_and_observation_layout():
    B = 3
    mod = load("barycenter_variance")
    venv = mod.VectorEnv(num_envs=B, duration=2.0)
    env = ResidualNSBVector(venv)
    plain = ResidualNSBVector(mod.VectorEnv(num_envs=B, duration=2.0), expert_in_obs=False)
    n, dim = venv.n_robots, venv.single_observation_space.shape[0]
    assert env.single_observation_space.shape == (dim + 2 * n,)
    assert env.observation_space.shape == (B, dim + 2 * n)
    assert plain.single_observation_space == venv.single_observation_space
    assert env.single_action_space == gym.spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
    assert env.action_space.shape == (B, 2 * n) and env.unwrapped is venv
    o, _ = env.reset(seed=0)
    assert o.dtype == np.float32 and env.observation_space.contains(o)
    r = np.random.default_rng(0).uniform(-1, 1, (B, 2 * n)).astype(np.float32)
    o, _, _, _, info = env.step(r)
    for k in INFO_KEYS:
        assert k in info and info["_" + k].all(), k
    for k in ("expert_action", "residual", "applied_action"):
        assert info[k].shape == (B, 2 * n), k
    np.testing.assert_array_equal(info["residual"], r.astype(np.float64))
    assert info["null_violation"].dtype == np.float64 and info["null_violation"].shape == (B,)
    assert info["projection_broken"].dtype == bool and info["saturated"].dtype == bool
    assert info["n_projection_broken"].dtype == np.int64
    assert "task_errors" in info and "collisions" in info  # the inner info is kept
    np.testing.assert_array_equal(o[:, -2 * n:], venv.expert_action())
    # the tasks each env protects: those of the single wrapper (all active tasks but the lowest)
    per_env = env.core.protected_tasks()
    assert len(per_env) == B and all(type(t[-1]).__name__ == "Barycenter" for t in per_env)
    assert ResidualNSBVector(venv, levels=0).core.protected_tasks() == [[]] * B


def test_levels_zero_is_project_none_and_levels_beyond_the_stack():
    B = 2
    mod = load("rigid_formation")
    envs = {lv: ResidualNSBVector(mod.VectorEnv(num_envs=B, duration=2.0), levels=lv)
            for lv in (0, 99)}
    none = ResidualNSBVector(mod.VectorEnv(num_envs=B, duration=2.0), project="none")
    for e in list(envs.values()) + [none]:
        e.reset(seed=0)
    n = none.core.n_robots
    r = np.random.default_rng(0).uniform(-1, 1, (B, 2 * n))
    np.testing.assert_array_equal(envs[0].actions(r), none.actions(r))
    # every task protected, the rigid formation and the barycenter with it: no correction left
    envs[99].actions(r)
    rep = envs[99]._report
    np.testing.assert_allclose(rep["applied_action"], rep["expert_action"], atol=1e-12)


def test_bad_input_raises_and_steps_nothing():
    B = 2
    mod = load("barycenter_variance")
    env = ResidualNSBVector(mod.VectorEnv(num_envs=B, duration=1.0))
    env.reset(seed=0)
    n = env.core.n_robots
    for bad in (np.zeros((B, 2 * n + 1)), np.zeros((B + 1, 2 * n)), np.zeros(2 * n)):
        with pytest.raises(ValueError, match=r"actions: expected shape"):
            env.step(bad)
    a = np.zeros((B, 2 * n))
    a[1, 3] = np.nan
    with pytest.raises(ValueError, match="residual: contains NaN or inf"):
        env.step(a)
    assert (env.unwrapped.sim.steps == 0).all()
    for kw, match in [({"scale": 0.0}, "scale"), ({"project": "x"}, "project"),
                      ({"levels": -1}, "levels"), ({"saturation": "x"}, "saturation"),
                      ({"expert_method": "x"}, "expert_method")]:
        with pytest.raises(ValueError, match=match):
            ResidualNSBVector(mod.VectorEnv(num_envs=B), **kw)
    with pytest.raises(TypeError, match="native nsb_gym batched env"):
        ResidualNSBVector(SyncVectorEnv([lambda: mod.GymEnv()]))


@pytest.mark.parametrize("method", ["layered", "motor_schema"])
def test_other_experts(method):
    B = 2
    mod = load("barycenter_variance")
    vec = ResidualNSBVector(mod.VectorEnv(num_envs=B), expert_method=method)
    singles = [ResidualNSB(mod.GymEnv(), expert_method=method) for _ in range(B)]
    vec.reset(seed=1)
    for i, e in enumerate(singles):
        e.reset(seed=1 + i)
    n = vec.core.n_robots
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, (B, 2 * n)).astype(np.float32)
        ov, *_ = vec.step(a)
        for i, e in enumerate(singles):
            o, *_ = e.step(a[i])
            np.testing.assert_allclose(ov[i], o, atol=TOL)


# ------------------------------------------------------------------------------------------------
# 3. BatchedVecEnv (SB3) with the residual wrapper
# ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sb3():
    return pytest.importorskip("stable_baselines3")


def test_batched_vec_env_with_residuals_matches_a_dummy_vec_env(sb3):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from nsb_gym.wrappers import BatchedVecEnv

    B, kw, opts = 3, dict(duration=1.5, variant="hard"), dict(scale=0.3, saturation="uniform")
    mod = load("barycenter_variance")
    native = mod.VectorEnv(num_envs=B, autoreset_mode=AutoresetMode.SAME_STEP, **kw)
    vec = BatchedVecEnv(ResidualNSBVector(native, **opts))
    ref = DummyVecEnv([lambda: ResidualNSB(mod.GymEnv(**kw), **opts)] * B)
    assert vec.observation_space == ref.observation_space
    assert vec.env_is_wrapped(ResidualNSBVector) == [True] * B
    assert vec.get_attr("n_robots")[0] == native.n_robots
    vec.seed(4)
    ref.seed(4)
    np.testing.assert_allclose(vec.reset(), ref.reset(), atol=TOL)
    n, ends = native.n_robots, 0
    rng = np.random.default_rng(3)
    for t in range(35):
        a = rng.uniform(-1, 1, (B, 2 * n)).astype(np.float32)
        vec.step_async(a)
        ref.step_async(a)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = vec.step_wait(), ref.step_wait()
        np.testing.assert_allclose(o1, o2, atol=TOL, err_msg=f"step {t}")
        np.testing.assert_allclose(r1, r2, atol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(i1, i2, strict=True):
            np.testing.assert_allclose(x["applied_action"], y["applied_action"], atol=TOL)
            assert x["saturated"] == y["saturated"] and x["n_projection_broken"] == \
                y["n_projection_broken"]
        for k in np.flatnonzero(d1):
            ends += 1
            np.testing.assert_allclose(i1[k]["terminal_observation"],
                                       i2[k]["terminal_observation"], atol=TOL)
            assert i1[k]["TimeLimit.truncated"] is True
    assert ends == 2 * B


def test_batched_vec_env_residual_option_and_shared_policy(sb3):
    from nsb_gym.wrappers import BatchedVecEnv

    B, gid = 2, "nsb_gym/BarycenterVariance-v0"
    opts = dict(scale=0.2, project="null")
    cen = BatchedVecEnv(gid, num_envs=B, residual=opts)
    sh = BatchedVecEnv(gid, policy="shared", num_envs=B, residual=opts)
    assert cen.residual is not None and cen.residual.core.scale == 0.2
    n, dim = sh.n, sh.native.obs_dim
    assert sh.num_envs == B * n and sh.observation_space.shape == (dim + 2,)
    cen.seed(1)
    sh.seed(1)
    oc, osh = cen.reset(), sh.reset()
    # entry b * n + i: robot i's own observation, then its own expert action
    np.testing.assert_array_equal(osh[:, :dim].reshape(B, -1), oc[:, :n * dim])
    np.testing.assert_array_equal(osh[:, dim:].reshape(B, -1), oc[:, n * dim:])
    a = np.random.default_rng(0).uniform(-1, 1, (B, 2 * n)).astype(np.float32)
    cen.step_async(a)
    sh.step_async(a.reshape(B * n, 2))
    (oc, rc, _, ic), (osh, rs, _, ish) = cen.step_wait(), sh.step_wait()
    np.testing.assert_array_equal(osh[:, dim:].reshape(B, -1), oc[:, n * dim:])
    np.testing.assert_array_equal(rs.reshape(B, n), np.repeat(rc[:, None], n, axis=1))
    for b in range(B):
        for i in range(n):
            e = ish[b * n + i]
            np.testing.assert_array_equal(e["applied_action"],
                                          ic[b]["applied_action"][2 * i:2 * i + 2])
            assert e["null_violation"] == ic[b]["null_violation"] and e["alive"]
    with pytest.raises(ValueError, match="residual"):
        BatchedVecEnv(gid, num_envs=B, residual=0.3)


def test_copies_of_the_wrapper_keep_the_final_state_expert():
    """With SAME_STEP the last observation carries the expert at the final state, in a copy or
    an unpickled wrapper too (their rebuilt native env starts without hooks); closing removes
    the hook."""
    import copy
    import pickle

    import gymnasium as gym
    from gymnasium.vector import AutoresetMode

    from nsb_gym.wrappers import ResidualNSBVector

    def final_differs(w):
        w.reset(seed=0)
        for _ in range(4):
            o, _, term, trunc, info = w.step(np.zeros((2, 12), np.float32))
            if "final_obs" in info:
                return not np.allclose(info["final_obs"][:, -12:], o[:, -12:])
        raise AssertionError("no episode ended")

    v = gym.make_vec("nsb_gym/BarycenterVariance-v0", num_envs=2, duration=0.3,
                     autoreset_mode=AutoresetMode.SAME_STEP)
    w = ResidualNSBVector(v)
    for wrapper in (w, copy.deepcopy(w), pickle.loads(pickle.dumps(w))):
        assert final_differs(wrapper)
        assert len(wrapper.unwrapped.autoreset_hooks) == 1
    w.close()
    assert w.unwrapped.autoreset_hooks == []


def test_pinned_robots_take_no_correction_and_the_rest_stays_in_the_null_space():
    """batch_pin_part: with robot 2 of every env pinned, the projected correction is 0 there and
    the protected rows (the barycenter, which couples every robot) still vanish."""
    from nsb_gym.controllers.projection import batch_pin_part

    rng = np.random.default_rng(3)
    B, n = 4, 5
    p = rng.uniform(0, 1, (B, n, 2))
    alive = np.ones((B, n), dtype=bool)
    alive[1, 4] = False
    task = Barycenter()
    pinned = np.zeros((B, n), dtype=bool)
    pinned[:, 2] = True
    parts = batch_task_parts(p, alive, [task]) + [batch_pin_part(alive, pinned)]
    proj = batch_projector_from_parts(alive, parts)
    d = proj.project(rng.normal(size=(B, n, 2)) * alive[..., None])
    assert not d[:, 2].any() or np.abs(d[:, 2]).max() < TOL
    for b in range(B):
        a = alive[b]
        J = augmented_jacobian(p[b][a], [task]).toarray()
        assert np.abs(J @ d[b][a].reshape(-1)).max() < TOL
    assert np.abs(d).max() > 1e-3  # something is left to move


@pytest.mark.parametrize("per_env", [False, True])
def test_batch_projector_with_the_stall_escape_equals_the_single_projector(per_env):
    """The stall supervisor's TangentEscape sets its speed per env or per vehicle, which the
    single path cannot take (the residual PPO on a v1 id failed with "speed: expected a scalar
    or shape (5,), got (2,)" once an escape started): its batched rows (own rows t_i / rho_i,
    pair rows on the other robot) give the single projector of each env with that env's speeds."""
    from nsb_gym.controllers import TangentEscape

    rng = np.random.default_rng(3)
    B, n = 4, 6
    for trial in range(40):
        p = rng.uniform(0, 1.0, (B, n, 2))
        alive = rng.uniform(size=(B, n)) > 0.15
        pts, segs = rng.uniform(0, 1.0, (2, 2)), rng.uniform(0, 1.0, (1, 2, 2))
        esc = TangentEscape(pts, segs, escape_range=0.3)
        speed = np.where(rng.uniform(size=(B, n)) > 0.4, rng.choice([-0.2, 0.3], (B, n)), 0.0)
        esc.speed = speed if trial % 2 else speed[:, 0]
        obst = ObstacleAvoidance(pts, segs, safe_distance=0.1, activation_range=0.3)
        v = rng.normal(size=(B, n, 2))
        out = batch_null_projector(p, alive, [obst, esc, Barycenter()], per_env=per_env).project(v)
        for b in range(B):
            a = alive[b]
            if not a.any():
                continue
            single = TangentEscape(pts, segs, escape_range=0.3)
            single.speed = (speed[b] if trial % 2 else np.full(n, speed[b, 0]))[a]
            ref, _ = _single(p[b][a], [obst, single, Barycenter()], v[b, a])
            np.testing.assert_allclose(out[b, a], ref, rtol=0, atol=TOL, err_msg=f"env {b}")
