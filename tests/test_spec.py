"""env.spec.max_episode_steps is the env's own cutoff for every variant (issue 15, item 3)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.registry import MISSIONS


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_spec_max_episode_steps_is_the_episode_length(name):
    gid = MISSIONS[name]
    assert gym.spec(gid).max_episode_steps is None  # no TimeLimit that could cut a variant
    env = gym.make(gid, duration=10 * gym.make(gid).unwrapped.config.dt)
    assert env.spec.max_episode_steps == 10
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, term, trunc, _ = env.step(env.unwrapped.expert_action())
        steps += 1
        done = term or trunc
    assert steps == 10 or (steps < 10 and term)


@pytest.mark.parametrize("gid,variant,steps", [("nsb_gym/BarycenterVariance-v0", "schedule", 950),
                                               ("nsb_gym/Manet-v0", "building", 2000),
                                               ("nsb_gym/RigidFormation-v0", "dynamic_obstacle", 400)])
def test_longer_or_shorter_variants_report_their_own_cutoff(gid, variant, steps):
    assert gym.make(gid, variant=variant).spec.max_episode_steps == steps


def test_remade_from_its_spec_the_env_runs_the_same_episode():
    env = gym.make("nsb_gym/RigidFormation-v0", duration=1.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        twin = gym.make(env.spec)  # adds a TimeLimit of the same 15 steps, which never cuts
    a, _ = env.reset(seed=1)
    b, _ = twin.reset(seed=1)
    n = 0
    while True:
        a, ra, ta, tra, _ = env.step(env.unwrapped.expert_action())
        b, rb, tb, trb, _ = twin.step(twin.unwrapped.expert_action())
        n += 1
        np.testing.assert_array_equal(a, b)
        assert (ra, ta, tra) == (rb, tb, trb)
        if ta or tra:
            break
    assert n == 15


@pytest.mark.parametrize("name", sorted(MISSIONS))
def test_copies_and_pickles_keep_the_spec(name):
    import copy
    import pickle

    env = gym.make(MISSIONS[name])
    env.reset(seed=0)
    for twin in (copy.deepcopy(env.unwrapped), pickle.loads(pickle.dumps(env)).unwrapped,
                 copy.deepcopy(env).unwrapped):
        assert twin.spec is not None and twin.spec.id == MISSIONS[name]
        assert twin.spec.max_episode_steps == env.spec.max_episode_steps
