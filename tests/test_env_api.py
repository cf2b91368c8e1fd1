"""API conformance of the mission environments: Gymnasium, Stable-Baselines3 and PettingZoo
checkers, spaces, determinism, input validation, pickling, rendering, truncation, the typed
properties, the escort robot loss, and the import-direction rule.

Every test is parametrized over :data:`nsb_gym.envs.registry.MISSIONS` and, where cheap, over the
variants of each mission. Episodes are kept short with ``duration=``.
"""

from __future__ import annotations

import os

os.environ["SDL_VIDEODRIVER"] = "dummy"  # headless pygame; set before anything imports pygame

import ast  # noqa: E402
import copy  # noqa: E402
import pickle  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env as gym_check_env  # noqa: E402
from gymnasium.utils.env_checker import data_equivalence  # noqa: E402
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test  # noqa: E402
from pettingzoo.utils.conversions import parallel_to_aec  # noqa: E402

import nsb_gym  # noqa: E402,F401  (registers the Gymnasium ids)
from nsb_gym.envs.registry import MISSIONS, SINGLE_ROBOT, load  # noqa: E402

try:  # noqa: E402
    from pettingzoo.test import state_test
except ImportError:  # pragma: no cover - older pettingzoo
    state_test = None

NAMES = list(MISSIONS)
# the only warnings the checkers may raise: our observation boxes are unbounded on purpose
INF_BOUNDS = re.compile(r"infinity|-infinity", re.IGNORECASE)
EXPERT_METHODS = ("nsb", "layered", "motor_schema")
RANDOM_START = [("barycenter_variance", v) for v in ("fixed", "schedule", "hard")] + \
    [("rigid_formation", "open")] + [("escort", v) for v in ("thesis", "static", "hard")]


#: defaults the generic tests give a mission whose own would break their step counts: they
#: assume the ground missions' 0.1 s control period (the vessel fleet's is 1 s, move to goal's
#: 0.05 s)
_TEST_DEFAULTS = {"vessel_fleet": {"dt": 0.1}, "manet": {"dt": 0.1, "n_substeps": 1},
                  "move_to_goal": {"dt": 0.1}}


class _Module:
    """A mission module whose constructors take :data:`_TEST_DEFAULTS` (kwargs still win)."""

    def __init__(self, name):
        self._m, self._kw = load(name), _TEST_DEFAULTS.get(name, {})

    def __getattr__(self, attr):
        f = getattr(self._m, attr)
        if attr in ("parallel_env", "env", "GymEnv") and self._kw:
            return lambda **k: f(**{**self._kw, **k})
        return f


def _module(name):
    return _Module(name)


def _make(name, **kwargs):
    """``gym.make`` of mission ``name`` with :data:`_TEST_DEFAULTS`."""
    return gym.make(MISSIONS[name], **{**_TEST_DEFAULTS.get(name, {}), **kwargs})


def _variants(name):
    return _module(name).raw_env.scenario_cls.config_cls.VARIANTS


VARIANT_CASES = [pytest.param(n, v, id=f"{n}-{v}") for n in NAMES for v in _variants(n)]


def _gym_id(name):
    return MISSIONS[name]


def _unexpected(records):
    return [str(w.message) for w in records if not INF_BOUNDS.search(str(w.message))]


def _same(a, b) -> bool:
    return data_equivalence(a, b, exact=True)


def _rollout_parallel(env, seed, until=None, actions_fn=None):
    """Reset with ``seed`` and step the NSB expert (or ``actions_fn(env)``) to truncation or to
    ``sim_time >= until``; returns the list of everything the env returned, plus state/positions."""
    obs, infos = env.reset(seed=seed)
    trace = [(obs, infos, env.state(), env.positions)]
    while env.agents and (until is None or env.sim_time < until - 1e-9):
        acts = actions_fn(env) if actions_fn else env.expert_actions()
        out = env.step(acts)
        trace.append(out + (env.state(), env.positions, env.sim_time))
    return trace


# ---------------------------------------------------------------------------------------------
# 1-2. Gymnasium and Stable-Baselines3 checkers
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_gymnasium_check_env(name, variant):
    env = _make(name, variant=variant)
    raw = env.unwrapped
    assert raw.spec is not None  # so check_env also runs the render checks of every render mode
    assert set(raw.metadata["render_modes"]) == {"human", "rgb_array"}
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        gym_check_env(raw)
    assert not _unexpected(rec), _unexpected(rec)
    env.close()


@pytest.mark.parametrize("render_mode", ["rgb_array", "human"])
@pytest.mark.parametrize("name", NAMES)
def test_gymnasium_check_env_with_render_mode(name, render_mode):
    env = _make(name, render_mode=render_mode, duration=2.0)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_close_check=False)
    assert not _unexpected(rec), _unexpected(rec)
    env.close()


@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_sb3_check_env(name, variant):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = _make(name, variant=variant)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        sb3_check_env(env.unwrapped, warn=True)
    assert not _unexpected(rec), _unexpected(rec)


# ---------------------------------------------------------------------------------------------
# 3. PettingZoo checkers
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_parallel_api(name, variant):
    m = _module(name)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parallel_api_test(m.parallel_env(variant=variant, duration=3.0), num_cycles=100)
    assert not _unexpected(rec), _unexpected(rec)


@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_parallel_seed(name, variant):
    m = _module(name)
    parallel_seed_test(lambda: m.parallel_env(variant=variant, duration=3.0))


@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_aec_api(name, variant):
    m = _module(name)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        api_test(m.env(variant=variant, duration=3.0), num_cycles=100)
    assert not _unexpected(rec), _unexpected(rec)


@pytest.mark.skipif(state_test is None, reason="pettingzoo.test has no state_test")
@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_state(name, variant):
    m = _module(name)
    state_test(m.env(variant=variant, duration=3.0), m.parallel_env(variant=variant, duration=3.0))


@pytest.mark.parametrize("name", NAMES)
def test_render_api(name):
    m = _module(name)
    render_test(lambda render_mode=None: parallel_to_aec(
        m.parallel_env(render_mode=render_mode, duration=2.0)))


@pytest.mark.parametrize("duration", [15.0, 18.0, 25.0])
def test_parallel_api_remove_failed_through_the_loss(duration):
    """remove_failed: the lost agent terminates at 13 s; the robot that comes back at 17 s is a
    new agent, robot_0_r1 (PettingZoo forbids reviving a terminated agent). Both PettingZoo API
    tests pass through the loss and the return (issue 11, item 6)."""
    m = _module("escort")
    assert "robot_0_r1" in m.parallel_env(remove_failed=True).possible_agents
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parallel_api_test(m.parallel_env(remove_failed=True, duration=duration), num_cycles=400)
        api_test(m.env(remove_failed=True, duration=duration), num_cycles=400)
    # by design the lost agent's last observation is all zeros (alive flag 0); an episode that
    # ends before the return never shows robot_0_r1, which PettingZoo's check notes
    expected = {"Observation numpy array is all zeros."}
    if duration < 17.0:
        expected.add("No agents present but not all possible_agents are terminated or truncated")
    left = [w for w in _unexpected(rec) if w not in expected]
    assert not left, left


# ---------------------------------------------------------------------------------------------
# 4. spaces
# ---------------------------------------------------------------------------------------------
OPTION_SETS = [
    pytest.param({}, id="defaults"),
    pytest.param({"expert_in_obs": True, "n_neighbours": 8, "n_obstacles": 0}, id="expert-wide"),
    pytest.param({"n_robots": 3, "n_neighbours": 5, "n_obstacles": 4}, id="three-robots"),
]


def _robots_ok(name, opts):
    """``opts`` without ``n_robots`` for a one-robot mission (chapter 3), which refuses others."""
    return {k: v for k, v in opts.items() if not (k == "n_robots" and name in SINGLE_ROBOT)}


@pytest.mark.parametrize("opts", OPTION_SETS)
@pytest.mark.parametrize("name", NAMES)
def test_parallel_spaces_match_observations(name, opts):
    env = _module(name).parallel_env(duration=3.0, **_robots_ok(name, opts))
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.action_space(a).shape == (2,) and env.action_space(a).dtype == np.float32
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(env.agents) == set(infos) == set(env.possible_agents)
    for _ in range(4):
        for a, o in obs.items():
            space = env.observation_space(a)
            assert isinstance(o, np.ndarray) and o.dtype == np.float32
            assert o.shape == space.shape == (env.obs_dim,)
            assert space.contains(o)
        s = env.state()
        assert s.dtype == np.float32 and s.shape == env.state_space.shape
        assert env.state_space.contains(s)
        np.testing.assert_array_equal(s.reshape(env.n_robots, -1),
                                      np.stack([obs[a] for a in env.possible_agents]))
        obs = env.step(env.expert_actions())[0]


@pytest.mark.parametrize("opts", OPTION_SETS)
@pytest.mark.parametrize("name", NAMES)
def test_gym_spaces_match_observations(name, opts):
    env = _make(name, duration=3.0, **_robots_ok(name, opts))
    raw = env.unwrapped
    assert env.observation_space.shape == (raw.n_robots * raw.obs_dim,)
    assert env.action_space.shape == (2 * raw.n_robots,) and env.action_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    for _ in range(4):
        assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
        assert env.observation_space.contains(obs)
        obs = env.step(raw.expert_action())[0]


@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_gym_and_parallel_run_the_same_simulation(name, variant):
    m = _module(name)
    par = m.parallel_env(variant=variant, duration=3.0)
    cen = m.GymEnv(variant=variant, duration=3.0)
    _, pinfo = par.reset(seed=11)
    gobs, ginfo = cen.reset(seed=11)
    np.testing.assert_array_equal(gobs, par.state())
    for _ in range(30):
        acts = par.expert_actions()
        np.testing.assert_array_equal(cen.expert_action(),
                                      np.concatenate([acts[a] for a in par.possible_agents]))
        _, prew, _, ptr, pinfo = par.step(acts)
        stacked = np.concatenate([acts[a] for a in par.possible_agents])
        gobs, grew, gterm, gtr, ginfo = cen.step(stacked)
        np.testing.assert_array_equal(gobs, par.state())
        a0 = par.possible_agents[0]
        assert grew == prew[a0] and gtr == ptr[a0] and gterm is False
        assert _same(ginfo, {k: v for k, v in pinfo[a0].items() if k != "alive"})


# ---------------------------------------------------------------------------------------------
# 5-6. full-episode determinism
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_parallel_full_episode_determinism(name, variant):
    m = _module(name)
    e1 = m.parallel_env(variant=variant, duration=5.0)
    e2 = m.parallel_env(variant=variant, duration=5.0)
    t1 = _rollout_parallel(e1, seed=7)
    t2 = _rollout_parallel(e2, seed=7)
    t3 = _rollout_parallel(e1, seed=7)  # re-seeding the same env replays the episode (no leaks)
    assert len(t1) == len(t2) == len(t3) == 51
    for k, (a, b, c) in enumerate(zip(t1, t2, t3, strict=True)):
        assert _same(a, b), f"step {k}: two envs with the same seed differ"
        assert _same(a, c), f"step {k}: reset(seed) did not replay the episode"


@pytest.mark.parametrize("name,variant",
                         [pytest.param(*c, id=f"{c[0]}-{c[1]}") for c in RANDOM_START])
def test_different_seed_different_start(name, variant):
    env = _module(name).parallel_env(variant=variant, duration=5.0)
    o1, _ = env.reset(seed=1)
    p1 = env.positions
    o2, _ = env.reset(seed=2)
    p2 = env.positions
    assert p1.shape == p2.shape
    assert not np.allclose(p1, p2), "different seeds gave the same initial positions"
    assert not all(np.array_equal(o1[a], o2[a]) for a in o1)
    cen = _module(name).GymEnv(variant=variant, duration=5.0)
    assert not np.array_equal(cen.reset(seed=1)[0], cen.reset(seed=2)[0])


@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_gym_full_episode_determinism(name, variant):
    traces = []
    for _ in range(2):
        env = _make(name, variant=variant, duration=5.0)
        env.action_space.seed(0)
        obs, info = env.reset(seed=3)
        trace = [(obs, info)]
        while True:
            a = env.action_space.sample()
            obs, rew, term, trunc, info = env.step(a)
            trace.append((a, obs, rew, term, trunc, info))
            if term or trunc:
                break
        traces.append(trace)
    assert len(traces[0]) == len(traces[1]) == 51
    for k, (a, b) in enumerate(zip(*traces, strict=True)):
        assert _same(a, b), f"step {k}: same seed and actions gave different results"


# ---------------------------------------------------------------------------------------------
# 7. input validation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_parallel_bad_actions_raise(name):
    env = _module(name).parallel_env(duration=3.0)
    env.reset(seed=0)
    good = env.expert_actions()
    a0 = env.agents[0]
    bad = [
        ({a0: np.zeros(3, np.float32)}, r"shape"),
        ({a0: np.zeros((1, 2), np.float32)}, r"shape"),
        ({a0: np.float32(0.5)}, r"shape"),
        ({a0: np.array([np.nan, 0.0], np.float32)}, r"NaN"),
        ({a0: np.array([0.0, np.inf], np.float32)}, r"NaN or inf"),
        ({"robot_99": np.zeros(2, np.float32)}, r"robot_99"),
        ({"bogus": np.zeros(2, np.float32)}, r"unknown.*'bogus'"),
    ]
    for patch, msg in bad:
        with pytest.raises(ValueError, match=msg):
            env.step(dict(good, **patch))
        assert env.sim_time == 0.0, "a rejected step must not advance the simulation"
    env.step(good)
    assert env.sim_time == pytest.approx(env.dt)


@pytest.mark.parametrize("name", NAMES)
def test_gym_bad_actions_raise(name):
    env = _make(name, duration=3.0)
    env.reset(seed=0)
    n = env.unwrapped.n_robots
    for a, msg in [(np.zeros(2 * n + 1, np.float32), r"expected shape"),
                   (np.zeros((n, 3), np.float32), r"expected shape"),
                   (np.zeros(1, np.float32), r"expected shape"),
                   (np.full(2 * n, np.nan, np.float32), r"NaN"),
                   (np.r_[np.zeros(2 * n - 1), np.inf].astype(np.float32), r"NaN or inf")]:
        with pytest.raises(ValueError, match=msg):
            env.step(a)
        assert env.unwrapped.sim_time == 0.0
    env.step(np.zeros(2 * n, np.float32))
    assert env.unwrapped.sim_time == pytest.approx(0.1)


@pytest.mark.filterwarnings("ignore:.*render_mode='ansi'")  # gym.make warns before the env raises
@pytest.mark.parametrize("name", NAMES)
def test_bad_constructor_arguments_raise(name):
    m = _module(name)
    for ctor in (m.parallel_env, m.env, m.GymEnv, lambda **k: _make(name, **k)):
        with pytest.raises(ValueError, match="bogus_option"):
            ctor(bogus_option=1)
        with pytest.raises(ValueError, match=r"variant.*'no_such_variant'"):
            ctor(variant="no_such_variant")
        with pytest.raises(ValueError, match="render_mode"):
            ctor(render_mode="ansi")


@pytest.mark.parametrize("name", NAMES)
def test_expert_methods(name):
    m = _module(name)
    par = m.parallel_env(duration=3.0)
    par.reset(seed=0)
    cen = m.GymEnv(duration=3.0)
    cen.reset(seed=0)
    for method in EXPERT_METHODS:
        acts = par.expert_actions(method)
        assert set(acts) == set(par.agents)
        for x in acts.values():
            assert x.dtype == np.float32 and x.shape == (2,) and np.all(np.abs(x) <= 1 + 1e-6)
        g = cen.expert_action(method)
        assert g.dtype == np.float32 and g.shape == cen.action_space.shape
    with pytest.raises(ValueError, match="unknown expert method 'bogus'"):
        par.expert_actions("bogus")
    with pytest.raises(ValueError, match="unknown expert method 'bogus'"):
        cen.expert_action("bogus")


# ---------------------------------------------------------------------------------------------
# 8. pickle / deepcopy
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["parallel", "gym", "gym_make", "aec"])
@pytest.mark.parametrize("name", NAMES)
def test_pickle_and_deepcopy(name, kind):
    m = _module(name)
    make = {"parallel": lambda: m.parallel_env(duration=3.0, render_mode="rgb_array"),
            "gym": lambda: m.GymEnv(duration=3.0, render_mode="rgb_array"),
            "gym_make": lambda: _make(name, duration=3.0, render_mode="rgb_array"),
            "aec": lambda: m.env(duration=3.0, render_mode="rgb_array")}[kind]
    env = make()
    env.reset(seed=5)
    env.render()  # a live renderer must not break copying
    if kind == "aec":
        for _ in range(len(env.agents)):
            env.step(np.zeros(2, np.float32))
    elif kind == "parallel":
        env.step(env.expert_actions())
    else:
        env.step(env.action_space.sample())
    ref = make()
    ref_obs = ref.reset(seed=9)
    for copied in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert type(copied) is type(env)
        assert copied.unwrapped.config == env.unwrapped.config
        obs = copied.reset(seed=9)
        if kind == "aec":
            assert _same(copied.observe(copied.agents[0]), ref.observe(ref.agents[0]))
            for _ in range(len(copied.agents)):  # one parallel step = one action per agent
                copied.step(np.zeros(2, np.float32))
        elif kind == "parallel":
            assert _same(obs, ref_obs)
            copied.step(copied.expert_actions())
        else:
            assert _same(obs, ref_obs)
            copied.step(copied.action_space.sample())
        assert copied.unwrapped.sim_time == pytest.approx(0.1)
        frame = copied.render()
        assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
        copied.close()
    # the original is untouched by copying
    assert env.unwrapped.sim_time == pytest.approx(0.1)


# ---------------------------------------------------------------------------------------------
# 9. rendering
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,variant", VARIANT_CASES)
def test_rgb_array_frames(name, variant):
    m = _module(name)
    frames = []
    for make in (lambda: m.parallel_env(variant=variant, render_mode="rgb_array", duration=5.0),
                 lambda: m.parallel_env(variant=variant, render_mode="rgb_array", duration=5.0)):
        env = make()
        env.reset(seed=4)
        first = env.render()
        for _ in range(40):
            env.step(env.expert_actions())
        frames.append((first, env.render()))
        env.close()
    cen = m.GymEnv(variant=variant, render_mode="rgb_array", duration=3.0)
    cen.reset(seed=4)
    gym_first = cen.render()
    for (first, last) in frames:
        for f in (first, last):
            assert isinstance(f, np.ndarray) and f.dtype == np.uint8
            assert f.ndim == 3 and f.shape[2] == 3 and f.shape[0] > 100 and f.shape[1] > 100
            assert len(np.unique(f.reshape(-1, 3), axis=0)) > 1, "frame is a single colour"
    np.testing.assert_array_equal(frames[0][0], frames[1][0])
    np.testing.assert_array_equal(frames[0][1], frames[1][1])
    np.testing.assert_array_equal(frames[0][0], gym_first)
    assert not np.array_equal(frames[0][0], frames[0][1]), "robots moved, the frame did not"
    assert m.parallel_env(duration=3.0).render() is None  # render_mode=None renders nothing


# ---------------------------------------------------------------------------------------------
# 10. truncation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_parallel_truncation_after_duration(name):
    env = _module(name).parallel_env(duration=1.0)
    env.reset(seed=0)
    for k in range(1, 11):
        agents = list(env.agents)
        obs, rew, term, trunc, info = env.step(env.expert_actions())
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(info) == set(agents)
        assert all(v is False for v in term.values())
        if k < 10:
            assert all(v is False for v in trunc.values()), f"truncated early at step {k}"
            assert env.agents == env.possible_agents
        else:
            assert all(v is True for v in trunc.values())
            assert env.agents == []
    assert env.sim_time == pytest.approx(1.0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    assert env.agents == env.possible_agents and env.sim_time == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_gym_truncation_after_duration(name):
    env = _make(name, duration=1.0)
    env.reset(seed=0)
    for k in range(1, 11):
        _, _, term, trunc, _ = env.step(env.unwrapped.expert_action())
        assert term is False
        assert trunc is (k == 10), f"step {k}: truncated={trunc}"
    assert env.unwrapped.sim_time == pytest.approx(1.0)


# ---------------------------------------------------------------------------------------------
# 11. typed properties and info
# ---------------------------------------------------------------------------------------------
def _check_info(info, name):
    assert isinstance(info["task_errors"], dict) and info["task_errors"]
    assert all(type(v) is float for v in info["task_errors"].values())
    assert type(info["collisions"]) is int and info["collisions"] >= 0
    assert type(info["min_separation"]) is float
    assert type(info["success"]) is bool


@pytest.mark.parametrize("name", NAMES)
def test_properties_and_info(name):
    m = _module(name)
    par = m.parallel_env(duration=3.0)
    cen = _make(name, duration=3.0)
    _, infos = par.reset(seed=0)
    _, ginfo = cen.reset(seed=0)
    for env in (par, cen.unwrapped):
        assert env.positions.shape == (env.n_robots, 2) and env.positions.dtype == np.float64
        assert env.sim_time == 0.0 and env.dt == pytest.approx(0.1)
        assert env.alive.shape == (env.n_robots,) and env.alive.all()
        if name == "escort":
            tp = env.target_position
            assert tp.shape == (2,) and np.all(np.isfinite(tp))
            np.testing.assert_allclose(tp, env.config.target_start)
        else:
            with pytest.raises(AttributeError, match="target_position"):
                env.target_position  # noqa: B018
            assert not hasattr(env, "target_position")
    for info in list(infos.values()) + [ginfo]:
        _check_info(info, name)
    task_keys = set(ginfo["task_errors"])
    for k in range(1, 6):
        _, _, _, _, infos = par.step(par.expert_actions())
        _, _, _, _, ginfo = cen.step(cen.unwrapped.expert_action())
        for env in (par, cen.unwrapped):
            assert env.sim_time == pytest.approx(0.1 * k, abs=1e-9)
            assert env.positions.shape == (int(env.alive.sum()), 2)
        for info in list(infos.values()) + [ginfo]:
            _check_info(info, name)
            assert set(info["task_errors"]) == task_keys  # same names every step
            assert info["sim_time"] == pytest.approx(0.1 * k, abs=1e-9)
        # the positions property is a copy: mutating it does not move the robots
        p = par.positions
        p[:] = 0.0
        assert not np.array_equal(par.positions, p)


# ---------------------------------------------------------------------------------------------
# 12. escort: the lost robot
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [pytest.param({}, id="default"),
                                    pytest.param({"lost_robot": 3}, id="robot3")])
def test_escort_lost_robot_keeps_its_slot(kwargs):
    env = _module("escort").parallel_env(variant="thesis", **kwargs)
    lost = env.config.lost_robot
    assert lost == kwargs.get("lost_robot", 0)
    name = env.possible_agents[lost]
    n = env.n_robots
    env.reset(seed=0)
    seen = {}
    obs = None
    while env.sim_time < 14.0 - 1e-9:
        obs, _, term, trunc, infos = env.step(env.expert_actions())
        seen[round(env.sim_time, 1)] = env.alive[lost]
        assert not any(term.values()) and not any(trunc.values())
    assert seen[12.9] and not seen[13.0], "the robot must be lost at t = 13 s"
    assert env.sim_time == pytest.approx(14.0)
    assert not env.alive[lost] and env.alive.sum() == n - 1
    assert env.positions.shape == (n - 1, 2)
    assert env.agents == env.possible_agents  # the agent keeps its slot
    assert obs[name][6] == 0.0 and not obs[name].any()
    assert infos[name]["alive"] is False and infos[name]["n_active"] == n - 1
    for a in env.agents:
        if a != name:
            assert obs[a][6] == 1.0
    assert not env.state().reshape(n, -1)[lost].any()
    assert not env.expert_actions()[name].any()
    while env.sim_time < 18.0 - 1e-9:
        obs, _, _, _, infos = env.step(env.expert_actions())
        seen[round(env.sim_time, 1)] = env.alive[lost]
    assert not seen[16.9] and seen[17.0], "the robot must be back at t = 17 s"
    assert env.alive.all() and env.positions.shape == (n, 2)
    assert obs[name][6] == 1.0 and infos[name]["alive"] is True
    env.reset(seed=0)  # a reset brings everything back
    assert env.alive.all() and env.positions.shape == (n, 2)


@pytest.mark.parametrize("variant", ["thesis", "hard"])
def test_escort_lost_robot_actions_are_ignored(variant):
    m = _module("escort")
    envs = [m.parallel_env(variant=variant, duration=20.0) for _ in range(2)]
    lost = envs[0].config.lost_robot
    name = envs[0].possible_agents[lost]
    for e in envs:
        e.reset(seed=1)
    n_lost_steps = 0
    while envs[0].agents:
        acts = envs[0].expert_actions()
        big, zero = dict(acts), dict(acts)
        if not envs[0].alive[lost]:
            n_lost_steps += 1
            big[name] = np.array([1.0, -1.0], np.float32)
            zero[name] = np.zeros(2, np.float32)
        out_big = envs[0].step(big) + (envs[0].positions,)
        out_zero = envs[1].step(zero) + (envs[1].positions,)
        assert _same(out_big, out_zero), \
            f"t = {envs[0].sim_time}: the lost robot's action had an effect"
    assert n_lost_steps == 40


@pytest.mark.parametrize("variant", ["thesis", "hard"])
def test_escort_restored_robot_starts_at_rest(variant):
    # the robot is put back at rest: with a zero action it must not move on a command it received
    # before the loss (hard: 0.12 s command period and a one-step command delay)
    # lost at 1 s, while the robots still move (at 13 s they rest and the quantized command is 0)
    env = _module("escort").parallel_env(variant=variant, duration=5.0, loss_time=1.0,
                                         return_time=2.0)
    lost = env.config.lost_robot
    name = env.possible_agents[lost]
    env.reset(seed=2)
    while env.sim_time < 2.0 - 1e-9:
        env.step(env.expert_actions())
    assert env.alive[lost]
    p0 = env.positions[lost].copy()
    for _ in range(2):
        acts = env.expert_actions()
        acts[name] = np.zeros(2, np.float32)
        env.step(acts)
    np.testing.assert_allclose(env.positions[lost], p0, atol=1e-9)


def test_escort_remove_failed():
    env = _module("escort").parallel_env(variant="thesis", remove_failed=True, duration=20.0)
    lost = env.config.lost_robot
    name = env.possible_agents[lost]
    back = f"{name}_r1"  # the robot that comes back is a new agent (PettingZoo: no revival)
    assert env.slot_of[back] == lost and back in env.possible_agents
    obs, _ = env.reset(seed=0)
    events = []
    while env.agents:
        before = list(env.agents)
        # the standard PettingZoo loop: one action per agent in env.agents, from obs[agent]
        acts = env.expert_actions()
        assert set(acts) == set(env.agents) and set(env.agents) <= set(obs)
        obs, rew, term, trunc, infos = env.step({a: acts[a] for a in env.agents})
        t = round(env.sim_time, 1)
        if term.get(name):
            events.append(("lost", t))
            assert not trunc[name] and infos[name]["alive"] is False
            assert name not in env.agents and len(env.agents) == env.n_robots - 1
            assert all(not term[a] for a in before if a != name)
        if back in env.agents and back not in before:
            events.append(("back", t))
            assert obs[back][6] == 1.0 and term[back] is False and trunc[back] is False
            assert name not in env.agents  # the terminated agent stays terminated
        if not env.alive[lost] and name not in before and env.agents:
            assert name not in env.agents and name not in obs
            with pytest.raises(ValueError, match="inactive"):
                env.step({name: np.zeros(2, np.float32)})
    assert events == [("lost", 13.0), ("back", 17.0)]
    assert env.sim_time == pytest.approx(20.0)
    # the AEC conversion runs through the loss and the return as well
    aec = _module("escort").env(remove_failed=True, duration=20.0)
    aec.reset(seed=0)
    for _agent in aec.agent_iter():
        _, _, te, tr, _ = aec.last()
        aec.step(None if te or tr else np.zeros(2, np.float32))
    assert aec.unwrapped.sim_time == pytest.approx(20.0)


# ---------------------------------------------------------------------------------------------
# 13. import direction
# ---------------------------------------------------------------------------------------------
PKG = Path(nsb_gym.__file__).resolve().parent
FORBIDDEN = ("pymunk", "gymnasium", "pettingzoo")


def test_envs_do_not_import_wrappers():
    if not (PKG / "wrappers" / "__init__.py").exists():
        pytest.skip("nsb_gym.wrappers does not exist (yet)")
    code = ("import sys, nsb_gym, nsb_gym.envs\n"
            "from nsb_gym.envs.registry import MISSIONS, load\n"
            "for n in MISSIONS:\n"
            "    load(n).parallel_env(duration=1.0).reset(seed=0)\n"
            "print(sorted(m for m in sys.modules if m.startswith('nsb_gym.wrappers')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, SDL_VIDEODRIVER="dummy"), timeout=120)
    assert out.stdout.strip() == "[]", out.stdout
    # and the wrappers package itself imports cleanly
    subprocess.run([sys.executable, "-c", "import nsb_gym.wrappers"], check=True, timeout=120,
                   env=dict(os.environ, SDL_VIDEODRIVER="dummy"))


def _imported_modules(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            f = node.func
            fname = getattr(f, "id", None) or getattr(f, "attr", "")
            if fname in ("__import__", "import_module") and isinstance(node.args[0].value, str):
                yield node.args[0].value


def test_controllers_do_not_import_simulation_or_rl_libraries():
    files = sorted((PKG / "controllers").rglob("*.py"))
    assert files
    libs = "|".join(FORBIDDEN)
    pattern = re.compile(rf"^\s*(import|from)\s+({libs})\b", re.MULTILINE)
    for f in files:
        text = f.read_text()
        assert not pattern.search(text), f"{f.name} imports a forbidden library"
        for mod in _imported_modules(f):
            root = mod.split(".")[0]
            assert root not in FORBIDDEN, f"{f.name} imports {mod}"
            assert not mod.startswith("nsb_gym.envs") and not mod.startswith("nsb_gym.wrappers"), \
                f"{f.name} imports {mod}"
        # relative imports may only stay inside controllers
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom) and node.level >= 2:
                raise AssertionError(f"{f.name}: relative import leaves nsb_gym.controllers")
    # at run time: importing every controllers module loads none of them (beyond what the
    # package's own __init__ loads to register the Gymnasium ids)
    code = ("import sys, pkgutil, importlib, nsb_gym\n"
            "before = set(sys.modules)\n"
            "import nsb_gym.controllers as c\n"
            "for m in pkgutil.iter_modules(c.__path__):\n"
            "    importlib.import_module('nsb_gym.controllers.' + m.name)\n"
            "new = set(sys.modules) - before\n"
            f"print(sorted(m for m in new if m.split('.')[0] in {FORBIDDEN!r}"
            " or m.startswith(('nsb_gym.envs.core', 'nsb_gym.wrappers'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         timeout=120)
    assert out.stdout.strip() == "[]", out.stdout
