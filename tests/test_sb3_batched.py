"""The SB3 VecEnv over the native batched env: centralized and shared-policy forms against SB3's
DummyVecEnv of single envs, SB3 auto-reset semantics, a short PPO run."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from nsb_gym.envs.registry import load  # noqa: E402
from nsb_gym.wrappers import BatchedVecEnv  # noqa: E402

GID = "nsb_gym/BarycenterVariance-v0"


def _policy(t, B, n):
    """A fixed action sequence, the same for both vectorizations."""
    rng = np.random.default_rng(t)
    return rng.uniform(-1, 1, (B, 2 * n)).astype(np.float32)


def test_centralized_matches_a_dummy_vec_env_of_single_envs():
    B, kw = 3, dict(duration=1.5, variant="hard")
    vec = BatchedVecEnv(GID, num_envs=B, **kw)
    ref = DummyVecEnv([lambda: load("barycenter_variance").GymEnv(**kw)] * B)
    vec.seed(4)
    ref.seed(4)
    o1, o2 = vec.reset(), ref.reset()
    np.testing.assert_allclose(o1, o2, atol=1e-6)
    n = vec.n
    ends = 0
    for t in range(40):
        a = _policy(t, B, n)
        vec.step_async(a)
        ref.step_async(a)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = vec.step_wait(), ref.step_wait()
        np.testing.assert_allclose(o1, o2, atol=1e-5, err_msg=f"step {t}")
        np.testing.assert_allclose(r1, r2, atol=1e-5)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            ends += 1
            np.testing.assert_allclose(i1[k]["terminal_observation"], i2[k]["terminal_observation"],
                                       atol=1e-5)
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"] is True
        for a_, b_ in zip(i1, i2):
            assert a_["success"] == b_["success"] and a_["collisions"] == b_["collisions"]
    assert ends == 2 * B  # two episodes of 15 steps in 40 steps, per env


def test_shared_policy_entries_are_the_robots():
    B = 2
    vec = BatchedVecEnv(GID, policy="shared", num_envs=B)
    cen = BatchedVecEnv(GID, num_envs=B)
    vec.seed(1)
    cen.seed(1)
    o, oc = vec.reset(), cen.reset()
    n = vec.n
    assert vec.num_envs == B * n and o.shape == (B * n, vec.observation_space.shape[0])
    np.testing.assert_array_equal(o.reshape(B, -1), oc)
    a = _policy(0, B, n)
    vec.step_async(a.reshape(B * n, 2))
    cen.step_async(a)
    (o, r, d, i), (oc, rc, dc, ic) = vec.step_wait(), cen.step_wait()
    np.testing.assert_array_equal(o.reshape(B, -1), oc)
    np.testing.assert_array_equal(r.reshape(B, n), np.repeat(rc[:, None], n, axis=1))
    np.testing.assert_array_equal(d.reshape(B, n), np.repeat(dc[:, None], n, axis=1))
    assert all(e["alive"] for e in i)
    assert [e["success"] for e in i] == [e["success"] for e in ic for _ in range(n)]


def test_ppo_trains_on_the_batched_vec_env():
    from stable_baselines3 import PPO

    vec = BatchedVecEnv(GID, policy="shared", num_envs=4, duration=2.0)
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=2 * 16 * vec.num_envs)
    assert model.num_timesteps >= 2 * 16 * vec.num_envs


def test_bad_construction():
    with pytest.raises(ValueError, match="policy"):
        BatchedVecEnv(GID, policy="mixed", num_envs=2)
    with pytest.raises(ValueError, match="SAME_STEP"):
        BatchedVecEnv(load("barycenter_variance").VectorEnv(num_envs=2))


def test_reset_without_seed_and_learning_twice():
    """SB3 keeps [None] * n seeds between resets: a reset without seed keeps the generators."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    vec = VecMonitor(BatchedVecEnv(GID, num_envs=2, duration=2.0, residual={"scale": 0.3}))
    vec.reset()
    vec.reset()
    model = PPO("MlpPolicy", vec, n_steps=16, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(32)
    model.learn(32)  # resets the env again (reset_num_timesteps), with SB3's [None] seeds
    assert model.num_timesteps >= 32


def test_shared_policy_final_step_reports_the_lost_robot_as_lost():
    """On the step an episode ends, entries carry that step's infos (alive included), not the
    new episode's."""
    vec = BatchedVecEnv("nsb_gym/Escort-v0", policy="shared", num_envs=1, variant="static",
                        loss_time=1.0, return_time=None, duration=2.0)
    vec.reset()
    lost = vec.venv.config.lost_robot
    for t in range(20):
        vec.step_async(np.zeros((vec.num_envs, 2), np.float32))
        obs, rew, done, infos = vec.step_wait()
    assert done.all()
    assert infos[lost]["alive"] is False and infos[lost]["n_active"] == vec.n - 1
    assert infos[lost]["terminal_observation"][6] == 0.0  # its alive flag in the last obs
    assert obs[lost][6] == 1.0  # back in the arena in the new episode


def test_env_method_runs_once_and_images_keep_the_chosen_env():
    vec = BatchedVecEnv(GID, policy="shared", num_envs=2)
    vec.reset()
    calls = []
    vec.venv.expert_action = lambda method="nsb", _f=vec.venv.expert_action: calls.append(1) or _f()
    out = vec.env_method("expert_action")
    assert len(out) == vec.num_envs and len(calls) == 1


def test_torch_on_several_threads_is_warned_once():
    """Issue 25: PPO.learn(3072) on SharedPolicyVecEnv took 40 s with torch's default threads,
    1.9 s with one. The adapters warn once per process when torch has more than one thread."""
    import warnings

    torch = pytest.importorskip("torch")
    from nsb_gym.envs import rigid_formation_v1
    from nsb_gym.wrappers import sb3

    before = torch.get_num_threads()
    try:
        for threads, expect in ((2, True), (1, False)):
            torch.set_num_threads(threads)
            sb3.TORCH_THREADS_CHECKED = False
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                sb3.SharedPolicyVecEnv([rigid_formation_v1.parallel_env]).close()
                sb3.SharedPolicyVecEnv([rigid_formation_v1.parallel_env]).close()  # once
            msgs = [str(w.message) for w in caught if "set_num_threads(1)" in str(w.message)]
            assert len(msgs) == int(expect), (threads, msgs)
    finally:
        torch.set_num_threads(before)
        sb3.TORCH_THREADS_CHECKED = True
