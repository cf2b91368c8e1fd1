"""Mission 2 batched (RigidFormationScenario): env i of a batch replays the single env seeded
s + i (every variant and expert method), past the 50 s inversion, and the outcomes over seeds;
per-env clocks, the ball's script, the layout and the start.

The single env is the B = 1 view of the same core (``GymEnv`` is ``VectorEnv(num_envs=1)``), so
the replay checks that the envs of one batch are independent: their offsets in the shared Pymunk
space, per-env generators, clocks and schedules.

What limits the replay (positions to 1e-9) and how the tests deal with it:

* contacts: the shared Pymunk space may solve an env's collision pairs in another order, so a
  run is compared only up to the first contact of the single run (most seeds here have none;
  "static_obstacles" with the motor schema touches a segment in every seed, after 19-32 steps
  for seeds 2-4);
* the world offsets of envs 1, 2, ... round positions by ~1e-15 m (env 0 sits at offset 0, as
  the single env does, and replays it bit for bit). "dynamic_obstacle" starts the robots exactly
  0.30 m apart, the robot rows' activation range: whether a neighbour's braking row exists hangs
  on that rounding, and from the ball's arrival (step ~67) the envs at an offset leave the single
  run by up to ~1e-2 m (a single env whose ``spacing`` is changed by 1e-15 m does the same). Its
  envs 1, 2 are compared over the first 60 steps, env 0 over 200;
* after the inversion (t = 50 s) the robots cross, and the braking supervisor amplifies 1e-14 m
  differences (single envs as much: a 1e-14 m shift of the target moves seed 0 by 3e-2 m at
  60 s); seeds 9-11 stay within 1e-9 over 600 steps, most others within 1e-9..1e-1.
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from nsb_gym.envs import rigid_formation_v0 as mission
from nsb_gym.envs.missions.rigid_formation import RigidFormationScenario

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))

B, STEPS, MIN_PREFIX = 3, 200, 15
VARIANTS = ("open", "static_obstacles", "dynamic_obstacle", "hard")
METHODS = ("nsb", "layered", "motor_schema")
#: first seed s of the batch (envs seeded s, s + 1, s + 2): 0 unless its singles touch something
#: in 200 steps (static_obstacles/layered: seeds 1, 5, 6, 7 hit a wall; hard/motor_schema: seeds
#: 0-6 touch a robot; static_obstacles/motor_schema: every seed touches a segment, compared up to
#: the first contact)
SEEDS = {("static_obstacles", "layered"): 2, ("static_obstacles", "motor_schema"): 2,
         ("hard", "motor_schema"): 22}
#: steps of "dynamic_obstacle" compared in the envs at an offset (see the module docstring)
DYNAMIC_OFFSET_STEPS = 60


def _batch(steps, method, seed, **kwargs):
    """Batch of B: positions (steps + 1, B, n, 2), rewards (steps, B), infos (steps,)."""
    venv = mission.VectorEnv(num_envs=B, **kwargs)
    venv.reset(seed=seed)
    pos, rew, infos = [venv.positions], [], []
    for _ in range(steps):
        _, r, _, _, info = venv.step(venv.expert_action(method))
        pos.append(venv.positions)
        rew.append(r)
        infos.append(info)
    return np.array(pos), np.array(rew), infos


def _single(seed, steps, method, **kwargs):
    """Single env (the B = 1 view): positions (steps + 1, n, 2), rewards (steps,), infos, and the
    number of steps before the first contact (``steps`` if none). No robot leaves the arena in
    mission 2: the view's ``positions`` (n_active, 2) are all n robots'."""
    env = mission.GymEnv(**kwargs)
    env.reset(seed=seed)
    pos, rew, infos = [env.unwrapped.positions], [], []
    clean = steps
    for k in range(steps):
        _, r, _, _, info = env.step(env.expert_action(method))
        pos.append(env.unwrapped.positions)
        rew.append(r)
        infos.append(info)
        if info["collisions"] and clean == steps:
            clean = k
    return np.array(pos), np.array(rew), infos, clean


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("method", METHODS)
def test_batch_env_i_replays_the_single_env_seeded_s_plus_i(variant, method):
    seed = SEEDS.get((variant, method), 0)
    pos, rew, infos = _batch(STEPS, method, seed, variant=variant)
    for i in range(B):
        p1, r1, _, clean = _single(seed + i, STEPS, method, variant=variant)
        if variant == "dynamic_obstacle" and i > 0:
            clean = min(clean, DYNAMIC_OFFSET_STEPS)
        assert clean >= MIN_PREFIX, f"env {i}: contact after {clean} steps"
        # positions after the steps before the first contact, their rewards
        np.testing.assert_allclose(pos[:clean + 1, i], p1[:clean + 1], rtol=0, atol=1e-9,
                                   err_msg=f"env {i}")
        np.testing.assert_allclose(rew[:clean, i], r1[:clean], rtol=0, atol=1e-9,
                                   err_msg=f"env {i}")
        if clean == STEPS:
            assert infos[-1]["collisions"][i] == 0


def test_replay_past_the_inversion():
    """600 steps of "open" (the line inverted at t = 50 s): task errors and success per step."""
    seed, steps = 9, 600
    _, _, infos = _batch(steps, "nsb", seed)
    for i in range(B):
        _, _, singles, clean = _single(seed + i, steps, "nsb")
        assert clean == steps, f"env {i}: contact at step {clean}"
        for k in range(steps):
            e1, e = singles[k]["task_errors"], infos[k]["task_errors"]
            assert e.keys() == e1.keys() == {"obstacle", "barycenter", "formation"}
            for name, v in e1.items():
                assert abs(e[name][i] - v) < 1e-9, (i, k, name)
            assert infos[k]["success"][i] == singles[k]["success"], (i, k)
        # the inversion happened (step 499 ends at t = 50 s): formation error jumps
        before, after = (singles[k]["task_errors"]["formation"] for k in (498, 499))
        assert after > before + 0.5
        assert singles[498]["success"] and not singles[499]["success"]


def test_outcomes_over_seeds_agree():
    """Seeds 0..7 of "open" to the end (100 s): contacts and final success, batch vs singles."""
    from fidelity_batch import batched_outcomes

    out = batched_outcomes(8, variant="open")
    for key in ("contact", "success"):
        assert abs(len(out["batch"][key]) - len(out["single"][key])) <= 2, (key, out)


def test_per_env_clocks_and_ball_script():
    """The inversion and the ball's push follow each env's own clock; the drawn target and slots
    are the mission card's (the line not inverted, centred on sigma_b,d)."""
    sc = RigidFormationScenario(mission.VectorEnv(num_envs=1).config, 3)
    off = sc.offsets(np.array([49.9, 50.0, 80.0]))
    np.testing.assert_array_equal(off[0], sc.line)
    np.testing.assert_array_equal(off[1], sc.line[::-1])
    np.testing.assert_array_equal(off[2], sc.line[::-1])
    assert sc.ball_script(np.zeros((3, 10))) is None
    cfg = mission.VectorEnv(num_envs=1, variant="dynamic_obstacle").config
    dyn = RigidFormationScenario(cfg, 3)
    np.testing.assert_array_equal(dyn.offsets(np.array([0.0, 50.0, 99.0]))[2], dyn.line)
    times = np.array([[2.99, 3.0], [14.99, 15.0], [0.0, 20.0]])
    v = dyn.ball_script(times)
    assert v.shape == (2, 3, 2)
    on = ~np.isnan(v).any(axis=-1)
    np.testing.assert_array_equal(on, [[False, True, False], [True, False, False]])
    np.testing.assert_array_equal(v[1, 0], cfg.ball_velocity)
    ex = dyn.draw_extras(1)
    assert ex.keys() == {"target", "slots", "legend"}
    np.testing.assert_array_equal(ex["target"], (0.75, 0.90))
    slots = ex["slots"]
    assert slots.shape == (6, 2)
    np.testing.assert_allclose(slots.mean(axis=0), (0.75, 0.90), rtol=0, atol=1e-12)
    step = 0.30 * np.array([np.cos(np.deg2rad(65.0)), np.sin(np.deg2rad(65.0))])
    np.testing.assert_allclose(np.diff(slots, axis=0), np.tile(step, (5, 1)), rtol=0, atol=1e-12)


def test_layout_and_start():
    """Two segments ("static_obstacles"); "dynamic_obstacle": the ball at ``ball_start`` and the
    six robots in their line slots, env 1 as the single env (nothing is drawn)."""
    lay = mission.VectorEnv(num_envs=2, variant="static_obstacles").scenario.layout()
    assert lay.segments.shape == (2, 2, 2) and lay.segment_radius == 0.005 and lay.ball is None
    venv = mission.VectorEnv(num_envs=2, variant="dynamic_obstacle")
    assert venv.scenario.layout().ball == 0.033
    obs, info = venv.reset(seed=4)
    single = mission.GymEnv(variant="dynamic_obstacle")
    o1, i1 = single.reset(seed=4)
    np.testing.assert_allclose(venv.sim.true_snap.ball[1], single.unwrapped.sim.ball_position[0],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(venv.sim.true_snap.ball[1], venv.config.ball_start, rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(venv.positions[1], venv.scenario.draw_extras(1)["slots"], rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(obs[1], o1, rtol=0, atol=1e-6)
    assert obs.shape == (2, single.observation_space.shape[0])
    assert set(info["task_errors"]) == set(i1["task_errors"])


def test_render_draws_the_chosen_env():
    pytest.importorskip("pygame")
    for variant in ("static_obstacles", "dynamic_obstacle"):
        venv = mission.VectorEnv(num_envs=3, variant=variant, render_mode="rgb_array")
        venv.reset(seed=0)
        venv.render_env = 2
        single = mission.GymEnv(variant=variant, render_mode="rgb_array")
        single.reset(seed=2)
        np.testing.assert_array_equal(venv.render(), single.render())
        venv.close()
        single.close()
