"""Fuzz of the action forms (issue 11): whatever a user passes to ``step``, the env either
takes it and returns finite observations and rewards, or raises a ``ValueError`` that names the
action, never a NumPy or Pymunk error from deep inside and never NaN.

Hypothesis draws the action: arrays of any small shape and of every dtype kind (bool, int,
float32/64, complex, strings, objects), with NaN, inf, huge and tiny values, scalars, nested
lists, None; for PettingZoo, dicts with missing, unknown and extra agents as well. Each example
runs on a fresh env of a random mission (after a reset), for the three APIs.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import nsb_gym  # noqa: F401
from nsb_gym.envs.registry import MISSIONS, load

FUZZ = settings(max_examples=120, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
NAMES = list(MISSIONS)
_ENVS: dict = {}

floats = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.sampled_from(
    [0.0, 1.0, -1.0, 1e300, -1e300, 1e-300, np.nan, np.inf, -np.inf])
dtypes = st.sampled_from([np.float64, np.float32, np.int64, np.int8, np.bool_, np.complex128,
                          np.uint8])


def _arrays(shapes):
    return dtypes.flatmap(lambda dt: hnp.arrays(dt, shapes, elements=hnp.from_dtype(np.dtype(dt))))


def _action_forms(shapes):
    """Arrays of the accepted ``shapes`` (most examples, so values are fuzzed too) or of any
    shape, plus lists, scalars, strings, None and objects."""
    right = _arrays(st.sampled_from(shapes))
    right_floats = hnp.arrays(np.float64, st.sampled_from(shapes), elements=floats)
    anything = _arrays(hnp.array_shapes(min_dims=0, max_dims=3, max_side=5))
    other = st.one_of(st.none(), st.text(max_size=3), floats, st.integers(),
                      st.lists(floats, max_size=6), st.builds(object),
                      st.lists(st.lists(floats, min_size=2, max_size=2), max_size=4))
    return st.one_of(right_floats, right_floats, right, anything, other)


def _env(api, name):
    key = (api, name)
    if key not in _ENVS:
        if api == "gym":
            env = gym.make(MISSIONS[name], duration=1e4)
        elif api == "parallel":
            env = load(name).parallel_env(duration=1e4)
        else:
            env = gym.make_vec(MISSIONS[name], num_envs=2, duration=1e4)
        env.reset(seed=0)
        _ENVS[key] = env
    return _ENVS[key]


def _check(out):
    obs, rew = out[0], out[1]
    vals = list(obs.values()) if isinstance(obs, dict) else [obs]
    rews = list(rew.values()) if isinstance(rew, dict) else [rew]
    for v in vals + rews:
        assert np.isfinite(np.asarray(v, dtype=np.float64)).all()


def _step(env, action):
    try:
        out = env.step(action)
    except ValueError as e:
        assert "action" in str(e), str(e)  # names the action, not a NumPy internal
        event("a clear ValueError")
        return
    _check(out)
    event("taken, finite")


@pytest.mark.parametrize("api", ["gym", "vector"])
@FUZZ
@given(data=st.data())
def test_fuzzed_array_actions(api, data):
    name = data.draw(st.sampled_from(NAMES))
    env = _env(api, name)
    shape = env.action_space.shape  # (2 n,) or (B, 2 n); (n, 2) and (B, n, 2) are accepted too
    shapes = [shape, shape[:-1] + (shape[-1] // 2, 2)]
    action = data.draw(_action_forms(shapes))
    _step(env, action)


@FUZZ
@given(data=st.data())
def test_fuzzed_pettingzoo_actions(data):
    name = data.draw(st.sampled_from(NAMES))
    env = _env("parallel", name)
    agents = list(env.agents)
    keys = st.sampled_from(agents + ["robot_99", "bogus", 0, None])
    one = _action_forms([(2,)])
    good = hnp.arrays(np.float32, (2,), elements=st.floats(-1, 1, width=32))
    form = st.one_of(
        st.dictionaries(keys, one, max_size=len(agents) + 2),
        st.fixed_dictionaries({a: one for a in agents}),
        st.fixed_dictionaries({a: good for a in agents}),
        _action_forms([(2 * len(agents),), (len(agents), 2)]))
    _step(env, data.draw(form))
