"""Safe-RL costs in info (issue 15, item 8) and Safety-Gymnasium's 6-tuple step."""

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.core.cost import step_costs
from nsb_gym.envs.registry import MISSIONS, load
from nsb_gym.wrappers import SafetyGymnasiumVectorWrapper, SafetyGymnasiumWrapper


def _terms(info):
    return sorted(k for k in info if k.startswith("cost_"))


def _check(info):
    terms = _terms(info)
    assert {"cost_contact", "cost_intrusion"} <= set(terms)
    assert info["cost"] == pytest.approx(sum(info[k] for k in terms))
    assert info["cost_contact"] == float(info["new_contacts"] > 0)
    assert info["cost_intrusion"] == float(info["task_errors"]["obstacle"] > 0)
    if "connected" in info:
        assert info["cost_connectivity"] == float(not info["connected"])
    else:
        assert "cost_connectivity" not in info


def _crowd(u):
    """Every robot at full speed toward the barycenter: contacts and intrusions follow."""
    p = u.positions
    a = p.mean(axis=0) - p
    a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-9)
    return a.reshape(-1).astype(np.float32)


def test_step_costs_scalar_and_batch():
    assert step_costs(0, 0.0) == {"cost": 0.0, "cost_contact": 0.0, "cost_intrusion": 0.0}
    assert step_costs(3, 0.01, connected=False)["cost"] == 3.0
    out = step_costs(np.array([0, 2, 0]), np.array([0.0, 0.0, 0.1]), np.array([True, False, True]))
    np.testing.assert_array_equal(out["cost"], [0.0, 2.0, 1.0])
    np.testing.assert_array_equal(out["cost_connectivity"], [0.0, 1.0, 0.0])


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_gym_info_cost_matches_its_metrics(name):
    env = gym.make(MISSIONS[name])
    _, info = env.reset(seed=3)
    _check(info)
    total = 0.0
    for _ in range(60):
        _, _, term, trunc, info = env.step(_crowd(env.unwrapped))
        _check(info)
        total += info["cost"]
        if term or trunc:
            break
    # 60 steps of crowding cost something on the ground (a lone robot has no one to crowd)
    if name not in ("vessel_fleet", "manet", "move_to_goal", "kick_to_goal"):
        assert total > 0


def test_manet_connectivity_break_costs():
    env = gym.make(MISSIONS["manet"])
    env.reset(seed=0)
    broken = 0.0
    for _ in range(300):
        a = np.tile([1.0, 0.0], env.unwrapped.n_robots).astype(np.float32)  # all drift away east
        _, _, term, trunc, info = env.step(a)
        _check(info)
        broken += info["cost_connectivity"]
        if term or trunc:
            break
    assert broken > 0


@pytest.mark.parametrize("name", ["rigid_formation", "manet"])
def test_parallel_infos_carry_cost(name):
    env = load(name).parallel_env()
    _, infos = env.reset(seed=1)
    for info in infos.values():
        _check(info)
    actions = {a: env.action_space(a).sample() for a in env.agents}
    _, _, _, _, infos = env.step(actions)
    for info in infos.values():
        _check(info)


@pytest.mark.parametrize("name", ["rigid_formation", "manet"])
def test_vector_cost_equals_single(name):
    vec = gym.make_vec(MISSIONS[name], num_envs=2, vectorization_mode="vector_entry_point")
    one = gym.make(MISSIONS[name])
    vec.reset(seed=5)
    one.reset(seed=5)
    for _ in range(30):
        a = one.unwrapped.expert_action()
        _, _, _, _, info1 = one.step(a)
        _, _, _, _, info = vec.step(np.stack([a, a]))
        for k in ["cost"] + _terms(info1):
            assert info[k].shape == (2,)
            assert info[k][0] == info1[k]


def test_safety_wrapper_six_tuple():
    env = SafetyGymnasiumWrapper(gym.make(MISSIONS["rigid_formation"]))
    env.reset(seed=0)
    costs = []
    for _ in range(80):
        out = env.step(_crowd(env.unwrapped))
        assert len(out) == 6
        obs, reward, cost, term, trunc, info = out
        assert isinstance(cost, float) and cost == info["cost"]
        costs.append(cost)
    assert sum(costs) > 0


def test_safety_wrapper_rejects_env_without_cost():
    env = SafetyGymnasiumWrapper(gym.make("CartPole-v1"))
    env.reset(seed=0)
    with pytest.raises(KeyError, match="no 'cost' entry"):
        env.step(0)


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_safety_vector_wrapper_reports_the_ended_steps_cost(mode):
    vec = SafetyGymnasiumVectorWrapper(gym.make_vec(
        MISSIONS["rigid_formation"], num_envs=2, vectorization_mode="vector_entry_point",
        autoreset_mode=gym.vector.AutoresetMode(mode), duration=1.0))
    vec.reset(seed=0)
    n = vec.unwrapped.n_robots
    ended = 0
    prev_done = np.zeros(2, bool)
    for _ in range(40):
        p = vec.unwrapped.sim.true_positions[:, :n]
        a = p.mean(axis=1, keepdims=True) - p
        a /= np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-9)
        obs, reward, cost, term, trunc, info = vec.step(a.reshape(2, -1).astype(np.float32))
        assert cost.shape == (2,)
        done = term | trunc
        if mode == "NextStep":
            np.testing.assert_array_equal(cost, info["cost"])
            if prev_done.any():  # the reset step: no step taken, no cost
                assert (cost[prev_done] == 0).all()
            ended += int(done.any())
            prev_done = done
        elif done.any():
            ended += 1
            np.testing.assert_array_equal(cost[done], info["final_info"]["cost"][done])
            np.testing.assert_array_equal(cost[~done], info["cost"][~done])
        else:
            np.testing.assert_array_equal(cost, info["cost"])
    assert ended >= 1
