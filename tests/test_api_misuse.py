"""API misuse gets a clear error (issue 11, item 3), for the Gymnasium, PettingZoo and native
batched envs of every mission."""

from __future__ import annotations

import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.registry import MISSIONS, SINGLE_ROBOT, load


@pytest.mark.parametrize("mission", list(MISSIONS))
def test_gymnasium_env_misuse(mission):
    env = load(mission).GymEnv(duration=0.3, dt=0.1)  # 3 steps (the vessels default to 1 s)
    n = env.n_robots
    with pytest.raises(RuntimeError, match=r"step\(\) called before reset\(\)"):
        env.step(np.zeros(2 * n))
    with pytest.raises(RuntimeError, match=r"expert_action\(\) called before reset\(\)"):
        env.expert_action()
    env.reset(seed=0)
    for bad, match in ((np.zeros(2 * n, complex), "real numbers"), (["a"] * (2 * n), "real numbers"),
                       (None, "real numbers"), (np.zeros(2 * n + 1), "shape"),
                       (np.full(2 * n, np.nan), "NaN or inf")):
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    for _ in range(3):
        _, _, _, trunc, _ = env.step(np.zeros(2 * n))
    assert trunc
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.zeros(2 * n))
    env.reset(seed=1)
    env.step(np.zeros(2 * n))  # a reset starts a new episode


@pytest.mark.parametrize("mission", list(MISSIONS))
def test_pettingzoo_env_misuse(mission):
    env = load(mission).parallel_env()
    with pytest.raises(RuntimeError, match=r"expert_actions\(\) called before reset\(\)"):
        env.expert_actions()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    n = env.n_robots
    for bad in (None, np.zeros((n, 2)), [np.zeros(2)] * n):
        with pytest.raises(ValueError, match="expected a dict agent -> action"):
            env.step(bad)
    a = {ag: np.zeros(2) for ag in env.agents}
    a[env.agents[0]] = np.array([1 + 1j, 0])
    with pytest.raises(ValueError, match=rf"actions\['{env.agents[0]}'\]: expected real numbers"):
        env.step(a)
    env.step({})  # missing agents get a zero reference (documented)


@pytest.mark.parametrize("mission", list(MISSIONS))
def test_vector_env_misuse(mission):
    venv = load(mission).VectorEnv(num_envs=2)
    with pytest.raises(RuntimeError, match=r"expert_action\(\) called before reset\(\)"):
        venv.expert_action()
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        venv.step(np.zeros(venv.action_space.shape, complex))


@pytest.mark.parametrize("n", [2, 10, 50])
@pytest.mark.parametrize("mission", list(MISSIONS))
def test_every_robot_starts_inside_the_arena_or_a_clear_error(mission, n):
    """Issue 11, item 7: no robot starts outside the walls (circular formation put 1 of 10 and
    41 of 50 there), in the single and the batched env."""
    mod = load(mission)
    for make in (lambda: mod.GymEnv(n_robots=n), lambda: mod.VectorEnv(num_envs=2, n_robots=n)):
        if mission in SINGLE_ROBOT:  # one robot (chapter 3): another count is a clear error
            with pytest.raises(ValueError, match="n_robots"):
                make()
            continue
        try:  # MANET: a team that cannot be drawn apart fails at construction
            env = make()
            env.reset(seed=0)
        except ValueError as e:
            assert "enlarge the arena" in str(e) or "antenna_start" in str(e)
            continue
        cfg = env.unwrapped.config
        x0, y0, x1, y1 = env.unwrapped.scenario.arena()
        p = np.asarray(env.unwrapped.sim.true_positions).reshape(-1, 2)
        m = cfg.robot_radius
        assert ((p[:, 0] > x0 + m) & (p[:, 0] < x1 - m) & (p[:, 1] > y0 + m)
                & (p[:, 1] < y1 - m)).all()


@pytest.mark.parametrize("batched", [False, True])
def test_an_overflowing_composition_raises(batched):
    """Issue 11, item 8: coordinates of 1e160 overflow float64 products; compose and motor
    schema raise a clear InvalidInput instead of returning non-finite velocities."""
    from nsb_gym.controllers import (
        AxisVariance,
        Barycenter,
        InvalidInput,
        ObstacleAvoidance,
        compose,
        motor_schema,
    )

    p = np.random.default_rng(0).uniform(0, 1, (6, 2)) * 1e160
    p = p[None] if batched else p
    stack = [(ObstacleAvoidance(), None), (Barycenter(), [0, 0]), (AxisVariance(), [1, 1])]
    with np.errstate(all="ignore"):
        for f in (compose, motor_schema):
            with pytest.raises(InvalidInput, match="overflowed"):
                f(p, stack)


def test_unclear_inputs_get_errors_naming_the_field():
    """Issue 25's reliability leftovers: a non-string variant, a dict where a sequence of points
    or segments goes, render() before reset() and render() without a render_mode."""
    import warnings

    import gymnasium as gym

    from nsb_gym.envs import rigid_formation_v1

    for bad in ([1, 2], {}, 3):
        with pytest.raises(ValueError, match="variant: expected a variant name"):
            gym.make("nsb_gym/RigidFormation-v1", variant=bad)
    with pytest.raises(ValueError, match="segments: expected a sequence of segments"):
        gym.make("nsb_gym/RigidFormation-v1", segments={})
    with pytest.raises(ValueError, match="obstacles: expected a sequence of points"):
        gym.make("nsb_gym/BarycenterVariance-v1", obstacles={})
    with pytest.raises(RuntimeError, match=r"render\(\) called before reset\(\)"):
        rigid_formation_v1.parallel_env(render_mode="rgb_array").render()
    env = gym.make("nsb_gym/RigidFormation-v1")
    env.reset(seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.render() is None
    assert any("render_mode" in str(w.message) for w in caught)


@pytest.mark.parametrize("gid, kw, match", [
    ("nsb_gym/RigidFormation-v1", {"position_noise": 1e300}, "position_noise: .* arena"),
    ("nsb_gym/RigidFormation-v1", {"drift_speed": 1e300}, "drift_speed: .* max_speed"),
    ("nsb_gym/RigidFormation-v1", {"spacing": 1e300}, "spacing: .* arena"),
    ("nsb_gym/CircularFormation-v1", {"radius": 1e300}, "radius: .* arena"),
    ("nsb_gym/Escort-v2", {"window": 1e300}, "window: .* arena"),
    ("nsb_gym/KickToGoal-v1", {"kick_distance": 1e300}, "kick_distance: .* arena"),
    ("nsb_gym/RigidFormation-v1", {"dt": 1e300}, "dt: .* duration"),
    ("nsb_gym/VesselFleet-v1", {"maneuver_period": 1e300}, "maneuver_period: .* duration"),
    ("nsb_gym/RigidFormation-v1", {"heading_noise": 10.0}, "heading_noise: .* pi"),
])
def test_absurd_magnitudes_are_refused_at_construction(gid, kw, match):
    """Finite but absurd values (issue 25: 1e300 gave inf observations or hung the vessel)."""
    import gymnasium as gym

    with pytest.raises(ValueError, match=match):
        gym.make(gid, **kw)


def test_a_vessel_gain_that_would_hang_the_integrator_is_an_error():
    import gymnasium as gym

    from nsb_gym.controllers import InvalidInput

    env = gym.make("nsb_gym/VesselFleet-v1", heading_gain=1e300)
    env.reset(seed=0)
    with pytest.raises(InvalidInput, match="RK4 substeps"):
        env.step(env.unwrapped.expert_action())


@pytest.mark.parametrize("kind", ["gym", "vector", "workers", "parallel"])
def test_reset_options_are_refused_not_ignored(kind):
    """Issue 25: ``reset(options=<garbage>)`` was ignored. The envs read no reset option, so a
    non-dict or an unknown key is a ValueError naming it (``{}`` and None pass); the PettingZoo
    envs refuse the keys that name a constructor setting and accept the others, since
    PettingZoo's own API test resets with ``{"options": 1}``; ``reset_mask`` is refused with
    what to use instead."""
    import warnings

    from nsb_gym.envs import rigid_formation_v1 as mod

    env = {"gym": lambda: mod.GymEnv(), "vector": lambda: mod.VectorEnv(num_envs=2),
           "workers": lambda: mod.VectorEnv(num_envs=2, num_workers=2),
           "parallel": lambda: mod.parallel_env()}[kind]()
    try:
        for ok in (None, {}):
            env.reset(seed=0, options=ok)
        with pytest.raises(ValueError, match="options: expected None or a dict, got list"):
            env.reset(options=[1])
        with pytest.raises(ValueError, match="reset_mask.*reset_done"):
            env.reset(options={"reset_mask": np.ones(2, bool)})
        with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['n_robots'\]"):
            env.reset(options={"n_robots": 9})
        if kind == "parallel":  # PettingZoo's API test's probe is accepted, without a warning
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                env.reset(options={"options": 1})
            assert not caught
        else:
            with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['options'\]"):
                env.reset(options={"options": 1})
    finally:
        env.close()


@pytest.mark.parametrize("field", ["obs_history", "n_neighbours", "n_obstacles"])
def test_observation_blocks_have_sane_maxima(field):
    """Issue 25: ``obs_history=10**6`` made a 2,000,026-entry observation."""
    import gymnasium as gym

    from nsb_gym.envs.core.config import MAX_LISTED, MAX_OBS_HISTORY

    top = MAX_OBS_HISTORY if field == "obs_history" else MAX_LISTED
    gym.make("nsb_gym/RigidFormation-v1", **{field: top})
    with pytest.raises(ValueError, match=f"{field}: expected an integer >= 0 and <= {top}"):
        gym.make("nsb_gym/RigidFormation-v1", **{field: 10 ** 6})


def test_manet_radio_and_team_size_errors_name_their_cause():
    """Issue 25: a short radio_range named d_min; 200 antennas drew for 30 s, then failed (1000:
    more than 150 s). The team that cannot be drawn apart now fails at construction."""
    import time

    import gymnasium as gym

    with pytest.raises(ValueError, match=r"radio_range: 5 m gives d_max .* d_min = 6 m"):
        gym.make("nsb_gym/Manet-v1", radio_range=5.0)
    for n in (200, 1000):
        t0 = time.perf_counter()
        with pytest.raises(ValueError, match=f"n_robots: {n} antennas cannot be drawn 4 m apart"):
            gym.make("nsb_gym/Manet-v1", n_robots=n)
        assert time.perf_counter() - t0 < 5.0
    gym.make("nsb_gym/Manet-v1", n_robots=200, antenna_start=tuple(
        (4.5 * (i % 10) - 20, 4.5 * (i // 10) - 40) for i in range(200)), start_box=100.0,
        arena=(-60.0, -80.0, 70.0, 140.0))  # given positions are not drawn: no such check


def test_a_misspelt_option_or_id_gets_a_suggestion():
    """Issue 25's newcomer review: a wrong kwarg listed 61 options with no hint."""
    import gymnasium as gym

    from nsb_gym.envs.registry import resolve

    with pytest.raises(ValueError, match="'n_robot': did you mean 'n_robots'"):
        gym.make("nsb_gym/Escort-v2", n_robot=5)
    with pytest.raises(ValueError, match="did you mean 'nsb_gym/RigidFormation-v0'"):
        resolve("nsb_gym/Rigid-v0")
