"""Gymnasium's RecordVideo on an nsb_gym env (issue 15, item 3): moviepy is in the render extra."""

import os

import gymnasium as gym
import pytest

import nsb_gym  # noqa: F401

pytest.importorskip("moviepy")


def test_record_video_writes_one_mp4_per_episode(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = RecordVideo(gym.make("nsb_gym/RigidFormation-v0", render_mode="rgb_array", duration=1.0),
                      str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    for seed in (0, 1):
        env.reset(seed=seed)
        done = False
        while not done:
            _, _, term, trunc, _ = env.step(env.unwrapped.expert_action())
            done = term or trunc
    env.close()
    files = sorted(os.listdir(tmp_path))
    assert files == ["rl-video-episode-0.mp4", "rl-video-episode-1.mp4"]
    import imageio.v2 as imageio

    frames = imageio.mimread(str(tmp_path / files[0]), memtest=False)
    assert len(frames) >= 10  # a frame per step of the 1 s episode (dt 0.1 s)
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3
