"""Escort escape window (issue 16, part 1): the :class:`~nsb_gym.controllers.Sides` task.

Its Jacobian against finite differences (single and batched), its O(n) pseudo-inverse and
projector against the dense ones, the mission's ``window_task`` option, and the thesis outcome it
exists for: every side within 2 cm of the window l = 0.40 m after the last event, as a rate over
seeds (``benchmarks/escort_window.py`` measures it for both tasks).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.controllers import Perimeter, Sides, compose
from nsb_gym.controllers.projection import batch_null_projector, null_projector
from nsb_gym.envs import escort_v0


def _fd_jacobian(f, p, h=1e-6):
    n = p.shape[0]
    J = np.zeros((f(p).shape[0], 2 * n))
    for c in range(2 * n):
        dp = np.zeros(2 * n)
        dp[c] = h
        J[:, c] = (f(p + dp.reshape(n, 2)) - f(p - dp.reshape(n, 2))) / (2 * h)
    return J


def _polygon(n, rng, c=(0.3, -0.2), r=0.4, jitter=0.15):
    ang = np.sort(rng.uniform(-np.pi, np.pi, n))
    rad = r + jitter * rng.uniform(-1, 1, (n, 1))
    return np.asarray(c) + rad * np.c_[np.cos(ang), np.sin(ang)]


@pytest.mark.parametrize("n", [3, 5, 6, 9])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sides_jacobian_matches_finite_differences_single(n, seed):
    rng = np.random.default_rng(seed)
    c = np.array([0.3, -0.2])
    p = _polygon(n, rng, c)
    t = Sides(c)
    J = t.jacobian(p)
    np.testing.assert_allclose(J, _fd_jacobian(t.value, p), atol=1e-8)
    np.testing.assert_allclose(t.sparse_jacobian(p).toarray(), J, atol=0)
    # the O(n) pseudo-inverse and projector are the dense ones (no damping here)
    x, v = rng.normal(size=n), rng.normal(size=(n, 2))
    Jp = np.linalg.pinv(J)
    np.testing.assert_allclose(t.velocity(p, x + t.value(p)).ravel(), Jp @ x, atol=1e-12)
    np.testing.assert_allclose(t.null_project(p, v).ravel(),
                               v.ravel() - Jp @ (J @ v.ravel()), atol=1e-12)
    # sides in angle order: row i is robot i's side to the robot before it
    order = np.argsort(np.arctan2(*(p - c).T[::-1]))
    q = p[order]
    np.testing.assert_allclose(t.value(p)[order], np.hypot(*(q - np.roll(q, 1, axis=0)).T))


@pytest.mark.parametrize("seed", [0, 1])
def test_sides_batched_matches_single_and_finite_differences(seed):
    rng = np.random.default_rng(seed)
    B, n = 6, 6
    c = rng.normal(scale=0.1, size=(B, 2))
    p = np.stack([_polygon(n, rng, c[b]) for b in range(B)])
    alive = rng.random((B, n)) > 0.3
    alive[0] = True
    alive[1, :] = [True, True, True, False, False, False]
    t = Sides(c)
    val = t.value(p, alive)
    x, v = rng.normal(size=(B, n)), rng.normal(size=(B, n, 2))
    vel = t.velocity(p, np.where(alive, x + val, 0.0), alive=alive)
    nv = t.null_project(p, v, alive)
    for b in range(B):
        a = alive[b]
        if a.sum() < 3:
            continue
        single = Sides(c[b])
        pa = p[b][a]
        np.testing.assert_allclose(val[b][a], single.value(pa), atol=1e-15)
        np.testing.assert_array_equal(val[b][~a], 0.0)

        def f(q, b=b, a=a):  # the batched value of env b, the others fixed
            pp = p.copy()
            pp[b][a] = q
            return t.value(pp, alive)[b][a]
        J = _fd_jacobian(f, pa)
        np.testing.assert_allclose(single.jacobian(pa), J, atol=1e-8)
        Jp = np.linalg.pinv(J)
        np.testing.assert_allclose(vel[b][a].ravel(), Jp @ x[b][a], atol=1e-7)
        np.testing.assert_allclose(nv[b][a].ravel(),
                                   v[b][a].ravel() - Jp @ (J @ v[b][a].ravel()), atol=1e-7)
        np.testing.assert_array_equal(vel[b][~a], 0.0)  # dead robots: no velocity,
        np.testing.assert_array_equal(nv[b][~a], v[b][~a])  # their entries pass through


def test_sides_batch_projector_equals_single():
    rng = np.random.default_rng(3)
    B, n = 4, 6
    p = np.stack([_polygon(n, rng) for _ in range(B)])
    alive = np.ones((B, n), dtype=bool)
    alive[2, 4] = False
    t = Sides((0.3, -0.2))
    v = rng.normal(size=(B, n, 2))
    out = batch_null_projector(p, alive, [t], per_env=False).project(v)
    for b in range(B):
        a = alive[b]
        np.testing.assert_allclose(out[b][a], null_projector(p[b][a], [t]).project(v[b][a]),
                                   atol=1e-10)


def test_sides_singular_configurations_stay_finite():
    t = Sides((0.0, 0.0))
    p = np.array([[0.4, 0.0], [0.4, 0.0], [-0.4, 0.0], [0.0, 0.4]])  # two coincident robots
    v = t.velocity(p, 0.4)
    assert np.isfinite(v).all() and np.isfinite(t.null_project(p, np.ones((4, 2)))).all()
    stack = [(t, 0.4)]
    assert np.isfinite(compose(p, stack)).all()


def test_window_task_option_is_validated():
    with pytest.raises(ValueError, match="window_task"):
        escort_v0.parallel_env(window_task="triangle")
    with pytest.raises(ValueError, match="window_task"):
        gym.make_vec("nsb_gym/Escort-v0", num_envs=2, vectorization_mode="vector_entry_point",
                     window_task=3)
    with pytest.raises(ValueError, match="gain_sides"):
        escort_v0.parallel_env(window_task="sides", gain_sides=-1.0)
    for task, cls in (("perimeter", Perimeter), ("sides", Sides)):
        env = escort_v0.parallel_env(window_task=task)
        env.reset(seed=0)
        sim = env.unwrapped.sim
        assert type(sim.scenario.stack(sim.snap)[-1][0]) is cls  # the lowest level
        env.step(env.expert_actions())
    assert escort_v0.parallel_env().unwrapped.scenario.cfg.window_task == "perimeter"  # default


# Measured (benchmarks/escort_window.py, thesis variant, 48 seeds): with the sides task every
# seed has all sides within 2 cm of l at most 3.2 s after the last push (t = 28 s); with the
# perimeter task none does by the end (40 s). At T = 33 s (5 s after) at least 15 of 16 seeds.
WINDOW_TASK = "sides"
def test_thesis_sides_within_2cm_of_the_window_after_the_last_event():
    B, T = 16, 33.0
    env = gym.make_vec("nsb_gym/Escort-v0", num_envs=B, vectorization_mode="vector_entry_point",
                       variant="thesis", window_task=WINDOW_TASK, duration=T + 1.0)
    env.reset(seed=100)
    u = env.unwrapped
    last = max([u.config.return_time] + [tp for tp, _ in u.config.pushes])
    assert last < T
    contacts = 0
    while True:
        _, _, term, trunc, info = env.step(u.expert_action())
        contacts += int(info["new_contacts"].sum())
        if info["sim_time"][0] >= T - 1e-9:
            break
        assert not (term | trunc).any()
    ok = info["task_errors"]["sides"] < 0.02
    env.close()
    assert ok.mean() >= 15 / 16, info["task_errors"]["sides"]
    assert contacts == 0
