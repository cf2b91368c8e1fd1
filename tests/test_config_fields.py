"""Every config field of every mission is checked at construction: bad values of each field
give a ValueError naming the field (issue 11's first part; the single and the batched envs share
the configs)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import nsb_gym  # noqa: F401
from nsb_gym.envs.core.fields import validate_fields
from nsb_gym.envs.registry import MISSIONS, load

CONFIGS = {m: load(m).raw_env.scenario_cls.config_cls for m in MISSIONS}
NAN, INF = float("nan"), float("inf")


def _bad_values(value):
    """Values of the wrong type or range for a field whose default is ``value``."""
    if isinstance(value, bool):
        return ["yes", 2, None, NAN]
    if isinstance(value, (int, np.integer)):
        return [1.5, NAN, "3", None, True, -10**9]
    if isinstance(value, float):
        return [NAN, INF, -INF, "0.1", None, True, (1.0,)]
    if isinstance(value, str):
        return [3, None, "no-such-value"]
    if isinstance(value, tuple):
        flat = np.asarray(value, dtype=object).ravel() if value else []
        out = ["abc", 3.0, None]
        if len(flat) and all(isinstance(x, (int, float)) for x in flat):
            out.append(tuple(NAN for _ in value) if np.ndim(value) == 1 else ((NAN, NAN),) * 2)
        return out
    return [NAN]


CASES = []
for mission, cls in CONFIGS.items():
    for f in dataclasses.fields(cls):
        default = f.default
        if default is None:  # an optional field: NaN, inf and strings are still wrong
            bad = [NAN, INF, "x", -1.0]
        else:
            bad = _bad_values(default)
        # None is allowed where the field's rule says optional, and variant=None is the default
        rules = {}
        for klass in reversed(cls.__mro__):
            rules.update(vars(klass).get("RULES", {}))
        if rules[f.name](None) is None or f.name == "variant":
            bad = [v for v in bad if v is not None]
        CASES += [(mission, f.name, v) for v in bad]


@pytest.mark.parametrize("mission, field, value", CASES,
                         ids=[f"{m}-{f}-{v!r}" for m, f, v in CASES])
def test_a_bad_field_value_is_a_clear_error_at_construction(mission, field, value):
    gid = MISSIONS[mission]
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        gym.make(gid, **{field: value})


def test_every_field_of_every_mission_config_has_a_rule_and_the_defaults_pass():
    for mission, cls in CONFIGS.items():
        for variant in cls.VARIANTS:
            env = gym.make(MISSIONS[mission], variant=variant)
            validate_fields(env.unwrapped.config)  # would name a field without a rule
    assert len(CASES) > 400


def test_a_field_without_a_rule_is_refused():
    from nsb_gym.envs.core.config import GroundConfig

    @dataclasses.dataclass(frozen=True)
    class Extra(GroundConfig):
        new_field: float = 1.0

    with pytest.raises(ValueError, match="new_field: Extra declares no rule"):
        Extra()
