"""SuperSuit's PettingZoo -> SB3 vector-env path on the parallel envs (the README's interop table)."""

import numpy as np
import pytest

ss = pytest.importorskip("supersuit")
pytest.importorskip("stable_baselines3")

from nsb_gym.envs.registry import load  # noqa: E402


def test_supersuit_vec_env_feeds_sb3_ppo():
    from stable_baselines3 import PPO

    par = load("rigid_formation").parallel_env(duration=2.0)
    n = len(par.possible_agents)
    venv = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(par), 2, num_cpus=0,
                                 base_class="stable_baselines3")
    assert venv.num_envs == 2 * n
    obs = venv.reset()
    assert obs.shape == (2 * n, par.observation_space(par.possible_agents[0]).shape[0])
    # PPO(seed=...) calls venv.seed(), which SuperSuit 3.11's ConcatVecEnv lacks: seed=None
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=40, n_epochs=1, device="cpu")
    model.learn(total_timesteps=2 * n * 16)
    actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
    obs, rew, done, infos = venv.step(actions)
    assert rew.shape == (2 * n,) and np.isfinite(rew).all()
    assert "cost" in infos[0] and "task_errors" in infos[0]
    venv.close()
