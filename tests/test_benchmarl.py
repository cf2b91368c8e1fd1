"""BenchMARL interop (issue 15): every mission a task; MAPPO trains on the batched env."""

import glob
import math
import os

import pytest

pytest.importorskip("benchmarl")

from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402

from nsb_gym.envs.registry import MISSIONS  # noqa: E402
from nsb_gym.wrappers.benchmarl import NSBTask  # noqa: E402


def test_every_mission_is_a_task():
    assert sorted(t.name.lower() for t in NSBTask) == sorted(MISSIONS)


def test_task_env_and_specs():
    task = NSBTask.ESCORT.get_task(config={"duration": 1.0})
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert env.batch_size == (3,)
    assert task.max_steps(env) == 10
    assert task.group_map(env) == {"agents": [f"robot_{i}" for i in range(6)]}
    assert set(task.observation_spec(env)["agents"].keys()) == {"observation"}
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=1, continuous_actions=False, seed=0, device="cpu")


def test_mappo_trains_one_iteration(tmp_path):
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_iters = 1
    cfg.on_policy_collected_frames_per_batch = 120
    cfg.on_policy_n_envs_per_worker = 4
    cfg.on_policy_n_minibatch_iters = 1
    cfg.on_policy_minibatch_size = 60
    cfg.evaluation_interval = 120
    cfg.evaluation_episodes = 2
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.save_folder = str(tmp_path)
    task = NSBTask.RIGID_FORMATION.get_task(config={"duration": 1.5})
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=cfg)
    exp.run()
    assert exp.n_iters_performed == 1 and exp.total_frames == 120
    (path,) = glob.glob(os.path.join(str(tmp_path), "**", "eval_reward_episode_reward_mean.csv"),
                        recursive=True)
    value = float(open(path).read().strip().splitlines()[-1].split(",")[-1])
    assert math.isfinite(value) and value < 0  # the team reward is a cost of task errors
    costs = glob.glob(os.path.join(str(tmp_path), "**", "collection_info_cost.csv"), recursive=True)
    assert costs, "the env's infos (cost) reach BenchMARL's logs"


def test_task_of_a_revision():
    task = NSBTask.RIGID_FORMATION.get_task(config={"env": "nsb_gym/RigidFormation-v1",
                                                    "duration": 1.0})
    env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")()
    assert env.venv.config.contacts == "solid" and task.max_steps(env) == 10
    assert task.config["env"] == "nsb_gym/RigidFormation-v1"  # the task's config is kept
    bad = NSBTask.ESCORT.get_task(config={"env": "nsb_gym/RigidFormation-v1"})
    with pytest.raises(ValueError, match="not one of escort"):
        bad.get_env_fun(num_envs=1, continuous_actions=True, seed=0, device="cpu")
