"""Observation bounds (issue 25): every observation lies in its space over long episodes, and the
entries the physics bounds are finite (``nsb_gym.envs.core.observe.obs_bounds``)."""

from __future__ import annotations

import numpy as np
import pytest

from nsb_gym.envs.core.observe import obs_bounds, position_box, walls_hold
from nsb_gym.envs.registry import load, load_latest

#: mission -> its features' finite entries when the positions are bounded (the others: 0, or
#: what the mission bounds whatever the positions)
FINITE_FEATURES = {"barycenter_variance": 4, "rigid_formation": 4, "circular_formation": 5,
                   "escort": 0, "vessel_fleet": 0, "manet": 8, "move_to_goal": 4,
                   "kick_to_goal": 4}
UNBOUNDED_FEATURES = {"circular_formation": 1, "manet": 2, "kick_to_goal": 4}
#: missions whose layout has a ball (the obstacles' relative positions stay infinite)
BALL = ("circular_formation", "escort", "kick_to_goal")

B = 16

# (mission, revision, kwargs, steps per policy): the newest revision and v0 of every mission,
# plus obstacles, the expert action and the action history, noise and a current
CASES = [
    ("barycenter_variance", "latest", {}, 300, True),
    ("barycenter_variance", "v0", dict(variant="schedule", obstacles=((1.0, 1.0), (0.5, 1.5)),
                                       expert_in_obs=True, obs_history=2), 400, True),
    ("barycenter_variance", "v0", dict(variant="drift"), 100, True),
    ("rigid_formation", "latest", dict(variant="static_obstacles", expert_in_obs=True), 300, True),
    ("rigid_formation", "v0", dict(variant="static_obstacles", obs_history=3), 300, True),
    ("rigid_formation", "v0", dict(n_robots=12, expert_in_obs=True), 200, True),
    ("rigid_formation", "v0", dict(drift_speed=0.4), 100, False),  # soft: 9 cm past the edge
    ("circular_formation", "latest", dict(obs_history=1), 300, True),
    ("circular_formation", "v0", {}, 300, True),
    ("escort", "latest", dict(expert_in_obs=True), 300, True),
    ("escort", "v0", {}, 300, True),
    ("vessel_fleet", "latest", dict(expert_in_obs=True), 60, False),
    ("vessel_fleet", "v0", dict(action="force", expert_in_obs=True, obs_history=1), 60, False),
    ("manet", "latest", dict(expert_in_obs=True), 120, True),
    ("manet", "v0", dict(obs_history=1), 120, True),
    ("manet", "v0", dict(variant="hard"), 60, False),
    ("move_to_goal", "latest", dict(expert_in_obs=True, obs_history=2), 300, True),
    ("move_to_goal", "v0", {}, 300, True),
    ("kick_to_goal", "latest", dict(expert_in_obs=True), 300, True),
    ("kick_to_goal", "v0", dict(variant="hard", obs_history=2), 300, False),
]


def _module(mission, revision):
    return load_latest(mission) if revision == "latest" else load(mission)


def _expected_finite(mission, env, bounded) -> dict:
    """Block -> the number of finite entries the bounds should have for ``env`` (``bounded``:
    whether its positions are)."""
    cfg, sl = env.config, env.obs_slices
    width = {k: s.stop - s.start for k, s in sl.items()}
    out = {"position": 2 * bounded, "heading_cos_sin": 2, "velocity": 0, "alive": 1,
           "neighbours": cfg.n_neighbours * (1 + 2 * bounded),
           "obstacles": cfg.n_obstacles * (1 + 2 * (bounded and mission not in BALL))}
    if "body_velocity" in sl:
        out["body_velocity"] = 0
    feats = [k for k, _ in env.scenario.feature_names]
    total = FINITE_FEATURES[mission] if bounded else UNBOUNDED_FEATURES.get(mission, 0)
    out["features"] = total
    for k in ("expert_action", "action_history"):
        if k in sl:
            out[k] = width[k]
    return out | {"_features": feats}


@pytest.mark.parametrize("mission,revision,kwargs,steps,bounded", CASES,
                         ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES)])
def test_observations_within_bounds(mission, revision, kwargs, steps, bounded):
    env = _module(mission, revision).VectorEnv(num_envs=B, **kwargs)
    space = env.single_observation_space
    low, high = env.obs_low, env.obs_high
    n, d = env.n_robots, env.obs_dim
    assert space.shape == (n * d,) and space.dtype == np.float32
    np.testing.assert_array_equal(space.low, np.tile(low, n))
    np.testing.assert_array_equal(space.high, np.tile(high, n))
    assert (low <= 0).all() and (high >= 0).all()  # a lost robot's zeros

    # the bounded blocks are finite, the others infinite
    assert (position_box(env.config, env.scenario) is not None) == bounded
    want = _expected_finite(mission, env, bounded)
    feats = want.pop("_features")
    sl = env.obs_slices
    fin = np.isfinite(low) & np.isfinite(high)
    assert np.isfinite(low).sum() == np.isfinite(high).sum() == fin.sum()
    got = {k: int(fin[sl[k]].sum()) for k in want if k != "features"}
    got["features"] = int(sum(fin[sl[k]].sum() for k in feats))
    assert got == want

    # long episodes (autoreset) of random actions, of random actions held for 3 s (the robots
    # driven into the walls and into each other) and of the expert: every observation in the space
    rng = np.random.default_rng(1)
    worst = np.full(d, -np.inf)  # the largest excess over the bounds seen, per entry
    for policy in ("random", "held", "expert"):
        obs, _ = env.reset(seed=7)
        for t in range(steps):
            o = obs.reshape(B, n, d)
            worst = np.maximum(worst, np.maximum(low - o, o - high).max(axis=(0, 1)))
            if policy == "expert":
                a = env.expert_action()
            elif policy == "random" or t % 30 == 0:
                a = rng.uniform(-1.0, 1.0, env.action_space.shape)
                if policy == "held":  # full speed
                    a /= np.abs(a).max(axis=1, keepdims=True)
            obs, *_ = env.step(a)
        assert space.contains(obs[0]) and env.observation_space.contains(obs)
    bad = {k: float(worst[s].max()) for k, s in sl.items() if worst[s].size and worst[s].max() > 0}
    assert not bad, f"observations outside the bounds by (per block) {bad}"


def test_walls_rule():
    """The walls hold the thesis' Kheperas and the solid drives; a current that takes soft
    Kheperas past the edge (0.4 m/s: ~9 cm; 4 m/s: through the walls) and vessels do not."""
    cfg = load("rigid_formation").VectorEnv(num_envs=1).config
    assert walls_hold(cfg)
    assert not walls_hold(type(cfg)(drift_speed=0.4))
    assert walls_hold(type(cfg)(drift_speed=0.4, contacts="solid"))
    assert walls_hold(type(cfg)(drift_speed=4.0, contacts="solid"))
    assert not walls_hold(type(cfg)(drift_speed=4.0))
    vessel = load("vessel_fleet").VectorEnv(num_envs=1)
    assert not walls_hold(vessel.config) and position_box(vessel.config, vessel.scenario) is None


def test_escape_is_unbounded():
    """Soft Kheperas in a 4 m/s current go through the walls: their positions are (rightly)
    left unbounded, and they do leave the arena's box widened by the walls."""
    env = load("barycenter_variance").VectorEnv(num_envs=2, drift_speed=4.0)
    assert position_box(env.config, env.scenario) is None
    assert not np.isfinite(env.obs_low[env.obs_slices["position"]]).any()
    env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step(np.zeros(env.action_space.shape))
    x0, y0, x1, y1 = env.scenario.arena()
    p = env.positions
    assert ((p[..., 0] < x0 - 0.19) | (p[..., 0] > x1 + 0.19) | (p[..., 1] < y0 - 0.19)
            | (p[..., 1] > y1 + 0.19)).any()


def test_single_and_parallel_spaces():
    """The Gymnasium env, the PettingZoo env's agents and its state carry the same bounds."""
    mod = load_latest("rigid_formation")
    vec = mod.VectorEnv(num_envs=1)
    g = mod.GymEnv()
    assert g.observation_space == vec.single_observation_space
    par = mod.parallel_env()
    par.reset(seed=0)
    for a in par.possible_agents:
        np.testing.assert_array_equal(par.observation_space(a).low, vec.obs_low)
        np.testing.assert_array_equal(par.observation_space(a).high, vec.obs_high)
    assert par.state_space == vec.single_observation_space
    low, high = obs_bounds(vec.config, vec.scenario)
    np.testing.assert_array_equal(low, vec.obs_low)
