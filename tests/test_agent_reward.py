"""Per-agent rewards (issue 14, ``agent_reward=True``): the agent's own formation share in place
of the team formation error, the rest team terms; the same in PettingZoo and the SB3 adapter."""

from __future__ import annotations

import numpy as np
import pytest

from nsb_gym.envs.registry import load

MISSIONS = {"rigid_formation": 5, "circular_formation": 6}


@pytest.mark.parametrize("mission", sorted(MISSIONS))
def test_parallel_rewards_are_per_agent(mission):
    n = MISSIONS[mission]
    mod = load(mission)
    team, per = mod.parallel_env(duration=2.0), mod.parallel_env(duration=2.0, agent_reward=True)
    o1, _ = team.reset(seed=4)
    o2, _ = per.reset(seed=4)
    rng = np.random.default_rng(0)
    scen = per.unwrapped.scenario if hasattr(per, "unwrapped") else per.scenario
    w = scen.reward_weights["formation"] / scen.error_scales["formation"]
    for _ in range(12):
        a = {ag: rng.uniform(-1, 1, 2).astype(np.float32) for ag in team.agents}
        o1, r1, _, _, i1 = team.step(a)
        o2, r2, _, _, i2 = per.step(a)
        ags = list(team.agents)
        assert len(set(r1.values())) == 1  # team reward
        rt = r1[ags[0]]
        ef_team = i1[ags[0]]["task_errors"]["formation"]
        for ag in ags:
            own = np.linalg.norm(o2[ag][9:11])  # the agent's own formation error (features 2-3)
            assert r2[ag] == pytest.approx(rt + w * (ef_team - np.sqrt(n) * own), abs=1e-5)
        assert len(set(np.round(list(r2.values()), 9))) > 1


def test_batched_adapter_gives_each_robot_its_reward():
    pytest.importorskip("stable_baselines3")
    from nsb_gym.wrappers import BatchedVecEnv

    bv = BatchedVecEnv("nsb_gym/RigidFormation-v0", policy="shared", num_envs=2, duration=1.0,
                       agent_reward=True)
    bt = BatchedVecEnv("nsb_gym/RigidFormation-v0", policy="shared", num_envs=2, duration=1.0)
    bv.seed(1), bt.seed(1)
    bv.reset(), bt.reset()
    rng = np.random.default_rng(2)
    for t in range(11):  # the episode ends at step 10; the next step is of a new episode
        a = rng.uniform(-1, 1, (10, 2))
        _, r, d, _ = bv.step(a)
        _, rt, _, _ = bt.step(a)
        r, rt = r.reshape(2, 5), rt.reshape(2, 5)
        assert np.all(r.mean(axis=1) >= rt[:, 0] - 1e-4)  # mean of shares <= the team norm
        assert np.ptp(r, axis=1).min() > 0
        assert d.all() == (t == 9)


def test_off_by_default_and_validated():
    env = load("rigid_formation").VectorEnv(num_envs=1, duration=1.0)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(env.expert_action())
    assert "agent_rewards" not in info
    with pytest.raises(ValueError, match="agent_reward"):
        load("rigid_formation").VectorEnv(num_envs=1, agent_reward="yes")


def test_reward_weights_kwarg():
    """``reward_weights`` replaces the mission's weights by name; unknown names are an error."""
    mod = load("circular_formation")
    envs = [mod.VectorEnv(num_envs=2, duration=1.0, **kw)
            for kw in ({}, {"reward_weights": {"swaps_left": 1.0, "barycenter": 2.0}})]
    for e in envs:
        e.reset(seed=3)
    _, r0, _, _, info = envs[0].step(envs[0].expert_action())
    _, r1, _, _, _ = envs[1].step(envs[1].expert_action())
    te = info["task_errors"]
    assert np.allclose(r1 - r0, -te["swaps_left"] - te["barycenter"] / 0.1)
    with pytest.raises(ValueError, match=r"unknown task\(s\) \['swap'\]"):
        mod.VectorEnv(num_envs=1, reward_weights={"swap": 1.0})
    got = []
    for kw in ({}, {"reward_weights": {"swaps_left": 1.0}}):  # the single-env core too
        single = mod.parallel_env(duration=1.0, **kw)
        single.reset(seed=3)
        _, rs, _, _, _ = single.step({a: np.zeros(2, np.float32) for a in single.agents})
        got.append(list(rs.values())[0])
    assert got[1] == pytest.approx(got[0] - 3.0)  # three swaps still to do
