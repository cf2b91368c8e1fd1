"""train/rllib_ppo.py's mission argument without Ray (the script imports ray lazily): a name
gives the v0 env, an id its revision (issue 25; it refused every revision id before)."""

import importlib.util
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _script():
    spec = importlib.util.spec_from_file_location(
        "rllib_ppo_script", os.path.join(ROOT, "train", "rllib_ppo.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_names_and_ids():
    from nsb_gym.envs import escort_v0, rigid_formation_v1

    mod = _script()
    assert mod._mission_module("escort") == ("escort", escort_v0)
    assert mod._mission_module("nsb_gym/Escort-v0") == ("escort", escort_v0)
    assert mod._mission_module("nsb_gym/RigidFormation-v1") == ("rigid_formation",
                                                                rigid_formation_v1)
    assert mod._mission_name("nsb_gym/RigidFormation-v1") == "rigid_formation"
    with pytest.raises(SystemExit, match="unknown mission"):
        mod._mission_module("nsb_gym/RigidFormation-v9")
