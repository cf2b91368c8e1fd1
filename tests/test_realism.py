"""Realism options (thesis 4.4.1): each changes the run, stays deterministic, and the expert copes."""

import numpy as np
import pytest

from nsb_gym.controllers.unicycle import point_offset_control, quantize, saturate_unicycle, wheel_speeds
from nsb_gym.envs import rigid_formation_v0

OPTIONS = [dict(wheel_quantization=True), dict(position_noise=0.005), dict(heading_noise=0.02),
           dict(command_period=0.12), dict(packet_loss=0.2), dict(command_delay=2),
           dict(drive="holonomic"), dict(variant="hard")]


def trajectory(steps=60, **kw):
    env = rigid_formation_v0.parallel_env(duration=steps * 0.1, **kw)
    env.reset(seed=3)
    out = []
    while env.agents:
        env.step(env.expert_actions())
        out.append(env.positions)
    return np.array(out), env


@pytest.mark.parametrize("kw", OPTIONS, ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()))
def test_option_changes_run_and_is_deterministic(kw):
    base, _ = trajectory()
    a, env = trajectory(**kw)
    b, _ = trajectory(**kw)
    assert np.array_equal(a, b)
    assert not np.allclose(a, base)


def test_hard_variant_still_forms_the_line():
    env = rigid_formation_v0.parallel_env(variant="hard", duration=45.0)
    env.reset(seed=0)
    while env.agents:
        _, _, _, _, infos = env.step(env.expert_actions())
    info = next(iter(infos.values()))
    assert env.config.command_period == pytest.approx(0.12) and env.config.wheel_quantization
    assert info["task_errors"]["barycenter"] < 0.05 and info["task_errors"]["formation"] < 0.1


def test_point_offset_tracks_the_offset_point():
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, 2))
    th = rng.uniform(-np.pi, np.pi, 20)
    b = 0.01
    v, w = point_offset_control(u, th, b)
    # velocity of the point b ahead: v h + b w h_perp  == u (exact linearization)
    h = np.stack([np.cos(th), np.sin(th)], 1)
    hp = np.stack([-np.sin(th), np.cos(th)], 1)
    assert np.allclose(v[:, None] * h + b * w[:, None] * hp, u)
    vs, ws = saturate_unicycle(v, w, 0.4, np.pi)
    assert np.all(np.abs(vs) <= 0.4 + 1e-12) and np.all(np.abs(ws) <= np.pi + 1e-12)
    assert np.allclose(vs * w, ws * v)  # curvature kept
    vr, vl = wheel_speeds(vs, ws, 0.053)
    assert np.allclose((vr + vl) / 2, vs) and np.allclose((vr - vl) / 0.053, ws)
    assert np.allclose(quantize(np.array([0.013, -0.005]), 0.008), [0.016, -0.008])
