"""Named observation slices (issue 15, item 4): they tile the observation and name what is there."""

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.registry import MISSIONS, load


def _tiles(slices, dim):
    i = 0
    for s in slices.values():
        assert s.start == i and s.stop >= s.start  # empty blocks (no obstacles) kept
        i = s.stop
    assert i == dim


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_slices_tile_every_api(name):
    env = gym.make(MISSIONS[name])
    u = env.unwrapped
    n = u.n_robots
    dim = env.observation_space.shape[0] // n
    _tiles(u.obs_slices, dim)
    assert {"position", "alive", "neighbours", "obstacles"} <= set(u.obs_slices)
    pz = load(name).parallel_env()
    a = pz.possible_agents[0]
    assert pz.observation_space(a).shape == (dim,)
    assert pz.unwrapped.obs_slices == u.obs_slices
    vec = gym.make_vec(MISSIONS[name], num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.unwrapped.obs_slices == u.obs_slices


@pytest.mark.parametrize("name", ["barycenter_variance", "rigid_formation", "circular_formation",
                                  "escort"])
def test_barycenter_slice_holds_the_barycenter_error(name):
    env = gym.make(MISSIONS[name])
    u = env.unwrapped
    obs, info = env.reset(seed=4)
    for _ in range(3):
        obs, _, _, _, info = env.step(u.expert_action())
    rows = obs.reshape(u.n_robots, -1)
    sl = u.obs_slices
    eb = rows[0, sl["barycenter_error"]]
    assert np.linalg.norm(eb) == pytest.approx(info["task_errors"]["barycenter"], rel=1e-5)
    np.testing.assert_allclose(rows[:, sl["position"]], u.positions, atol=1e-6)
    np.testing.assert_array_equal(rows[:, sl["alive"]][:, 0], 1.0)


def test_optional_blocks_hold_the_expert_and_the_last_actions():
    env = gym.make(MISSIONS["rigid_formation"], expert_in_obs=True, obs_history=2)
    u = env.unwrapped
    sl = u.obs_slices
    assert list(sl)[-2:] == ["expert_action", "action_history"]
    env.reset(seed=0)
    a1 = env.action_space.sample()
    env.step(a1)
    a2 = env.action_space.sample()
    obs, *_ = env.step(a2)
    rows = obs.reshape(u.n_robots, -1)
    np.testing.assert_allclose(rows[:, sl["expert_action"]], u.expert_action().reshape(u.n_robots, 2),
                               atol=1e-6)
    hist = rows[:, sl["action_history"]]
    np.testing.assert_allclose(hist[:, 0:2], a2.reshape(u.n_robots, 2), atol=1e-6)  # newest first
    np.testing.assert_allclose(hist[:, 2:4], a1.reshape(u.n_robots, 2), atol=1e-6)


def test_vessel_own_block_names_the_body_velocities():
    u = gym.make(MISSIONS["vessel_fleet"]).unwrapped
    assert u.obs_slices["body_velocity"] == slice(6, 9)


@pytest.mark.parametrize("opts", [{"expert_in_obs": True}, {"obs_history": 2}])
def test_force_actions_widen_the_action_blocks(opts):
    vec = gym.make_vec(MISSIONS["vessel_fleet"], num_envs=2, vectorization_mode="vector_entry_point",
                       action="force", **opts)
    obs, _ = vec.reset(seed=0)
    obs, *_ = vec.step(np.zeros(vec.action_space.shape, np.float32))
    sl = vec.unwrapped.obs_slices
    last = list(sl.values())[-1]
    assert last.stop == obs.shape[1] // vec.unwrapped.n_robots
    assert last.stop - last.start == 3 * opts.get("obs_history", 1)
