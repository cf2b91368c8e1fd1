"""The embodiment interface: the config's drive selects it, each embodiment's field rules are
checked at construction, and the batched drive moves robots as the commands say."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.core.embodiment import EMBODIMENTS, HolonomicDisc, Khepera, make_embodiment
from nsb_gym.envs.registry import load


@pytest.mark.parametrize("kw, match", [
    (dict(max_turn_rate=-1.0), "max_turn_rate: expected a finite number > 0"),
    (dict(heading_offset=float("nan")), "heading_offset: expected a finite number > 0"),
    (dict(robot_radius="a"), "robot_radius: expected a finite number > 0"),
    (dict(max_speed=float("inf")), "max_speed: expected a finite number > 0"),
    (dict(wheel_quantization="yes"), "wheel_quantization: expected True or False"),
    (dict(wheel_quantization=2), "wheel_quantization: expected True or False"),
    (dict(drive="tank"), r"drive: expected one of \['holonomic', 'unicycle'\]"),
    (dict(drive="holonomic", max_turn_rate=0.0), "max_turn_rate"),
])
def test_embodiment_fields_are_checked_at_construction(kw, match):
    assert {"max_turn_rate", "heading_offset", "wheel_quantization"} <= set(Khepera.RULES)
    with pytest.raises(ValueError, match=match):
        gym.make("nsb_gym/BarycenterVariance-v0", **kw)
    with pytest.raises(ValueError, match=match):
        load("barycenter_variance").VectorEnv(num_envs=2, **kw)


def test_drive_selects_the_embodiment():
    assert set(EMBODIMENTS) == {"unicycle", "holonomic", "vessel", "antenna"}
    # a ground mission has no vessel fields: "vessel" is refused at construction
    with pytest.raises(ValueError, match=r"drive: expected one of \['holonomic', 'unicycle'\]"):
        load("rigid_formation").VectorEnv(num_envs=2, drive="vessel")
    for drive, cls in (("unicycle", Khepera), ("holonomic", HolonomicDisc)):
        venv = load("rigid_formation").VectorEnv(num_envs=2, drive=drive)
        assert type(venv.sim.embodiment) is cls
        assert make_embodiment(venv.config, 2, venv.n_robots).glyph == cls.glyph


def test_holonomic_disc_moves_by_its_command():
    """A reference of 0.2 m/s along +x moves a disc 2 cm along x in one 0.1 s period."""
    venv = load("barycenter_variance").VectorEnv(num_envs=2, drive="holonomic", n_robots=2)
    venv.reset(seed=0)
    sim = venv.sim
    p0 = sim.true_positions.copy()
    a = np.zeros((2, 2, 2))
    a[..., 0] = 0.5
    venv.step(a.reshape(2, -1))
    d = sim.true_positions - p0
    np.testing.assert_allclose(d[..., 0], 0.02, atol=1e-6)
    np.testing.assert_allclose(d[..., 1], 0.0, atol=1e-9)


def test_khepera_heading_control_turns_toward_the_reference():
    """A Khepera facing away from its reference turns toward it (point-offset control) rather
    than moving along it at once."""
    venv = load("barycenter_variance").VectorEnv(num_envs=1, n_robots=2)
    venv.reset(seed=0)
    sim = venv.sim
    th0 = sim.true_headings.copy()
    ref = th0 + np.pi / 2  # a reference 90 deg to the left of each robot's heading
    a = 0.5 * np.stack([np.cos(ref), np.sin(ref)], axis=-1)
    venv.step(a.reshape(1, -1))
    turned = np.angle(np.exp(1j * (sim.true_headings - th0)))
    assert (turned > 0.1).all(), turned  # counter-clockwise, toward the reference


def test_antenna_slots_have_their_own_speed_limits_and_a_stopped_antenna_stays():
    """MANET's embodiment: antennas saturate at max_speed (1.5 m/s), the robot slot at
    robot_speed (1 m/s), per slot; a frozen antenna ignores its command; the radio gives r_max
    = 24 m and d_max = 16 m at power 1, and r_max = 24 sqrt(2) m at power 2 (free space)."""
    from nsb_gym.envs.core.embodiment import Antenna

    venv = load("manet").VectorEnv(num_envs=2, n_robots=3, antenna_power=(1.0, 2.0, 1.0))
    emb = venv.sim.embodiment
    assert type(emb) is Antenna and emb.n == 4
    np.testing.assert_allclose(emb.speed_limit, [1.5, 1.5, 1.5, 1.0])
    np.testing.assert_allclose(emb.r_max, [24.0, 24.0 * np.sqrt(2.0), 24.0, 24.0])
    np.testing.assert_allclose(emb.d_max, [16.0, 16.0 * np.sqrt(2.0), 16.0, 16.0])
    u = emb.command(np.ones((2, 4, 2)))
    np.testing.assert_allclose(np.linalg.norm(u, axis=2), [[1.5, 1.5, 1.5, 1.0]] * 2)
    mask = np.zeros((2, 4), dtype=bool)
    mask[1, 2] = True
    emb.freeze(mask)
    u = emb.command(np.ones((2, 4, 2)))
    assert not u[1, 2].any() and u[0, 2].any()
    emb.clear(np.ones((2, 4), dtype=bool))
    assert not emb.frozen.any()
    with pytest.raises(ValueError, match="drive"):
        load("manet").VectorEnv(num_envs=1, drive="holonomic")
