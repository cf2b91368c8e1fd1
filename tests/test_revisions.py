"""Every revision id (``registry.REVISIONS``): registered, its defaults applied on every
surface, the v0 behaviour one kwarg set away, the API checkers, copies and seeding."""

from __future__ import annotations

import copy
import importlib
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import nsb_gym  # noqa: F401
from nsb_gym.envs.registry import GYM_IDS, MISSIONS, REVISIONS, SINGLE_ROBOT, load_latest

ISSUE24 = [gid for gid, m in REVISIONS.items() if m.endswith("_v1") and "vessel" not in m
           and "escort" not in m] + ["nsb_gym/Escort-v2"]


def _make(gid, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # gymnasium: "v0 is out of date"
        return gym.make(gid, **kw)


def _v0(gid):
    return gid.rsplit("-v", 1)[0] + "-v0"


@pytest.mark.parametrize("gid", sorted(REVISIONS))
def test_defaults_on_every_surface_and_v0_one_kwarg_set_away(gid):
    mod = importlib.import_module(f"nsb_gym.envs.{REVISIONS[gid]}")
    kw = mod.V0_KWARGS
    single = _make(gid).unwrapped.config
    vec = gym.make_vec(gid, num_envs=2, vectorization_mode="vector_entry_point").unwrapped.config
    par = mod.parallel_env().config
    for cfg in (single, vec, par):
        for k, v in kw.items():
            assert getattr(cfg, k) == v, (gid, k)
    assert mod.parallel_env().metadata["name"] == REVISIONS[gid]
    base = _make(_v0(gid)).unwrapped.config
    assert any(getattr(base, k) != v for k, v in kw.items())
    # the v0 values of those fields make the v0 config back
    back = _make(gid, **{k: getattr(base, k) for k in kw}).unwrapped.config
    assert back == base


@pytest.mark.parametrize("gid", ISSUE24)
def test_issue24_revisions_have_solid_contacts_and_the_stall_supervisor(gid):
    """Solid contacts everywhere; the stall supervisor where there are obstacle levels."""
    env = _make(gid)
    cfg = env.unwrapped.config
    assert cfg.contacts == "solid"
    if GYM_IDS[_v0(gid)] in SINGLE_ROBOT:  # chapter 3: its own supervisor, no obstacle levels
        assert cfg.stall_escape == "none" and not hasattr(env.unwrapped.scenario, "levels")
        with pytest.raises(ValueError, match="stall_escape.*no obstacle levels"):
            _make(gid, stall_escape="tangent")
    else:
        assert cfg.stall_escape == "tangent"
        assert env.unwrapped.scenario.levels.stall is not None
    assert load_latest(GYM_IDS[_v0(gid)]).__name__.endswith(REVISIONS[gid])


@pytest.mark.parametrize("gid", ISSUE24)
def test_api_checkers_copies_and_seeding(gid):
    mod = importlib.import_module(f"nsb_gym.envs.{REVISIONS[gid]}")
    parallel_api_test(mod.parallel_env(duration=1.0), num_cycles=12)
    a = _make(gid)
    a.reset(seed=5)
    for _ in range(15):
        a.step(a.unwrapped.expert_action())
    for twin in (copy.deepcopy(a), pickle.loads(pickle.dumps(a))):
        assert twin.unwrapped.spec.id == gid
        assert type(twin.unwrapped) is type(a.unwrapped)
        for _ in range(10):
            oa, *_ = a.step(a.unwrapped.expert_action())
            ot, *_ = twin.step(twin.unwrapped.expert_action())
        np.testing.assert_array_equal(oa, ot)
        a.reset(seed=5)
        for _ in range(15):
            a.step(a.unwrapped.expert_action())


def test_the_trainers_take_every_revision(tmp_path):
    """make_gym_env / make_parallel_env / make_vec_env build a revision id with its defaults,
    and a short shared-policy PPO run trains on one (issue 25: the trainers refused them)."""
    import json

    pytest.importorskip("stable_baselines3")
    from nsb_gym.training.common import make_gym_env, make_parallel_env, make_vec_env
    from nsb_gym.training.ppo import main

    for gid in sorted(REVISIONS):
        kw = importlib.import_module(f"nsb_gym.envs.{REVISIONS[gid]}").V0_KWARGS
        cfg = make_gym_env({"env": gid}).unwrapped.config
        assert all(getattr(cfg, k) == v for k, v in kw.items()), gid
    assert make_parallel_env({"env": "nsb_gym/Escort-v2"}).config.contacts == "solid"
    venv = make_vec_env({"env": "nsb_gym/RigidFormation-v1", "multiagent": True}, 2, 0)
    assert venv.num_envs == 2 * 5
    out = tmp_path / "v1"
    assert main(["--env", "nsb_gym/RigidFormation-v1", "--env-kwargs",
                 json.dumps({"duration": 1.0}), "--multiagent", "--n-envs", "2", "--n-steps",
                 "10", "--batch-size", "50", "--n-epochs", "1", "--timesteps", "100",
                 "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress",
                 "--no-tensorboard", "--no-curve", "--out", str(out)]) == 0
    assert json.loads((out / "config.json").read_text())["env"] == "nsb_gym/RigidFormation-v1"
    with pytest.raises(ValueError, match="not an nsb_gym id"):
        make_gym_env({"env": "nsb_gym/RigidFormation-v9"})


def test_every_ground_mission_has_an_issue24_revision():
    ground = [m for m in MISSIONS if m != "vessel_fleet"]
    assert sorted(GYM_IDS[_v0(g)] for g in ISSUE24) == sorted(ground)


def test_the_zero_residual_runs_through_the_stall_escape_and_equals_the_expert():
    """Issue 25: the trainer's NSB reference on RigidFormation-v1 (seeds 10000-10001, whole
    episodes) failed once the stall supervisor's escape started ("speed: expected a scalar or
    shape (5,), got (2,)": the residual projector took the escape task env by env). The zero
    residual is the expert: same returns."""
    pytest.importorskip("stable_baselines3")
    from nsb_gym.training.callbacks import episode_returns

    spec = {"env": "nsb_gym/RigidFormation-v1", "env_kwargs": {}, "residual": {},
            "multiagent": False}
    seeds = [10000, 10001]
    zero, _ = episode_returns("zero_residual", spec, seeds)
    expert, _ = episode_returns("nsb", spec, seeds)
    np.testing.assert_allclose(zero, expert, rtol=1e-6)


def test_the_cli_defaults_are_the_newest_revision_and_one_torch_thread():
    """Issue 25's newcomer review: `nsb-gym train` without --env trained on RigidFormation-v0,
    and `nsb-gym evaluate` ran torch on its default threads (18 s against 9 s)."""
    from nsb_gym.envs.registry import latest_id
    from nsb_gym.training import evaluate, ppo

    assert ppo.build_parser().parse_args([]).env == latest_id("rigid_formation")
    assert evaluate.build_parser().parse_args([]).torch_threads == 1
