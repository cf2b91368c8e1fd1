"""TorchRL interop (issue 15): flat infos, check_env_specs on both adapters, batched rollouts."""

import copy

import gymnasium as gym
import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

from torchrl.envs.utils import check_env_specs  # noqa: E402

import nsb_gym  # noqa: E402,F401
from nsb_gym.envs.registry import MISSIONS, load  # noqa: E402
from nsb_gym.wrappers.torchrl import (  # noqa: E402
    FlatInfoParallel,
    NSBTorchRLEnv,
    flatten_info,
    make_torchrl_env,
    unflatten_info,
)


def test_flatten_roundtrip():
    info = {"task_errors": {"obstacle": 0.0, "barycenter": 1.5}, "cost": 1.0, "alive": True}
    flat = flatten_info(info)
    assert flat == {"task_errors/obstacle": 0.0, "task_errors/barycenter": 1.5, "cost": 1.0,
                    "alive": True}
    assert unflatten_info(flat) == info


def test_flat_parallel_env_keeps_every_entry():
    env = load("rigid_formation").parallel_env()
    flat = FlatInfoParallel(load("rigid_formation").parallel_env())
    _, infos = env.reset(seed=2)
    _, finfos = flat.reset(seed=2)
    for a in env.agents:
        assert unflatten_info(finfos[a]) == infos[a]
        assert not any(isinstance(v, dict) for v in finfos[a].values())


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_check_env_specs_pettingzoo(name):
    env = make_torchrl_env(name, seed=0)
    check_env_specs(env)
    td = env.rollout(4)
    assert ("robot", "info", "task_errors/obstacle") in td.keys(True, True) or \
        ("next", "robot", "info", "task_errors/obstacle") in td.keys(True, True)


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_check_env_specs_batched(name):
    env = NSBTorchRLEnv(name, num_envs=3, seed=0)
    check_env_specs(env)


def test_batched_rollout_equals_native_vector_env():
    B = 3
    env = NSBTorchRLEnv("rigid_formation", num_envs=B, seed=7)
    ref = gym.make_vec(MISSIONS["rigid_formation"], num_envs=B, vectorization_mode="vector_entry_point")
    td = env.reset()
    obs, _ = ref.reset(seed=7)
    np.testing.assert_array_equal(td["agents", "observation"].numpy().reshape(B, -1), obs)
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, ref.action_space.shape).astype(np.float32)
        td["agents", "action"] = torch.as_tensor(a.reshape(B, env.n_agents, -1))
        out = env.step(td)["next"]
        obs, rew, term, trunc, info = ref.step(a)
        np.testing.assert_array_equal(out["agents", "observation"].numpy().reshape(B, -1), obs)
        np.testing.assert_allclose(out["agents", "reward"].numpy()[:, 0, 0], rew, rtol=1e-6)
        np.testing.assert_array_equal(out["info", "task_errors/formation"].numpy(),
                                      info["task_errors"]["formation"])
        np.testing.assert_array_equal(out["info", "cost"].numpy(), info["cost"])
        td = out


def test_partial_reset_resets_only_the_ended_env():
    env = NSBTorchRLEnv("rigid_formation", num_envs=2, seed=0, duration=0.5)
    td = env.reset()
    for _ in range(5):  # 5 steps of 0.1 s: both envs truncate
        td = env.step(env.rand_action(td))["next"]
    assert td["done"].all()
    td = env.step(env.rand_action(env.reset()))["next"]  # a full reset then one step
    np.testing.assert_allclose(td["info", "sim_time"].numpy(), [0.1, 0.1])
    # end only env 1: give it a shorter clock, by running env 0 from a later reset
    venv = env.venv
    venv._autoreset[:] = [False, True]
    reset = torch.tensor([[False], [True]])
    out = env.reset(td.set("_reset", reset))
    np.testing.assert_allclose(out["info", "sim_time"].numpy(), [0.1, 0.0])
    with pytest.raises(ValueError, match="running"):
        env.reset(out.set("_reset", torch.tensor([[True], [False]])))


def test_reset_done_is_part_of_the_replay_record():
    venv = load("rigid_formation").VectorEnv(num_envs=2, duration=0.3)
    venv.reset(seed=4)
    a = np.zeros(venv.action_space.shape, np.float32)
    for _ in range(3):
        venv.step(a)
    obs, _ = venv.reset_done()
    venv.step(a + 0.5)
    twin = copy.deepcopy(venv)
    np.testing.assert_array_equal(twin.positions, venv.positions)
    np.testing.assert_array_equal(twin.sim_time, venv.sim_time)


def test_rollout_through_robot_loss():
    # default: fixed agents, the lost robot's info["alive"] false
    td = make_torchrl_env("escort", seed=0).rollout(150)  # a robot is lost at about 13 s
    alive = td["next", "robot", "info", "alive"].bool()
    assert (~alive).any() and alive[0].all()
    with pytest.raises(ValueError, match="remove_failed"):
        make_torchrl_env("escort", remove_failed=True)


def test_a_revision_id_builds_that_revision():
    """A Gymnasium id picks the revision (the mission name alone is its v0 env)."""
    from nsb_gym.envs import escort_v2, rigid_formation_v1

    env = NSBTorchRLEnv("nsb_gym/RigidFormation-v1", num_envs=2, seed=0)
    assert env.mission == "rigid_formation"
    for k, v in rigid_formation_v1.V0_KWARGS.items():
        assert getattr(env.venv.config, k) == v
    assert NSBTorchRLEnv("rigid_formation", num_envs=1).venv.config.contacts != "solid"
    pz = make_torchrl_env("nsb_gym/Escort-v2", seed=0)
    cfg = pz._env.unwrapped.config
    for k, v in escort_v2.V0_KWARGS.items():
        assert getattr(cfg, k) == v
    with pytest.raises(ValueError, match="not an nsb_gym id"):
        NSBTorchRLEnv("nsb_gym/RigidFormation-v9")
