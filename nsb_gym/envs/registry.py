"""The one registry of nsb_gym missions: name -> (module, Gymnasium id).

Everything that iterates over missions (Gymnasium registration, tests, benchmarks, the CLI) reads
this dict; adding a mission is one line here plus its module.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MISSIONS", "GYM_IDS", "SINGLE_ROBOT", "REVISIONS", "load", "load_latest",
           "latest_id", "resolve", "register_all"]

#: mission name -> Gymnasium id (the module is ``nsb_gym.envs.<name>_v0``)
MISSIONS = {
    "barycenter_variance": "nsb_gym/BarycenterVariance-v0",
    "rigid_formation": "nsb_gym/RigidFormation-v0",
    "circular_formation": "nsb_gym/CircularFormation-v0",
    "escort": "nsb_gym/Escort-v0",
    "vessel_fleet": "nsb_gym/VesselFleet-v0",
    "manet": "nsb_gym/Manet-v0",
    "move_to_goal": "nsb_gym/MoveToGoal-v0",
    "kick_to_goal": "nsb_gym/KickToGoal-v0",
}
GYM_IDS = {v: k for k, v in MISSIONS.items()}
#: missions of one robot (thesis chapter 3): their configs refuse ``n_robots`` other than 1
SINGLE_ROBOT = ("move_to_goal", "kick_to_goal")
#: later revisions of a mission (CHANGELOG.md's versioning policy): id -> module; the v0 ids
#: above keep their defaults
REVISIONS = {"nsb_gym/Escort-v1": "escort_v1",
             "nsb_gym/VesselFleet-v1": "vessel_fleet_v1",
             # issue 24: solid contacts and the stall supervisor
             "nsb_gym/BarycenterVariance-v1": "barycenter_variance_v1",
             "nsb_gym/RigidFormation-v1": "rigid_formation_v1",
             "nsb_gym/CircularFormation-v1": "circular_formation_v1",
             "nsb_gym/Escort-v2": "escort_v2",
             "nsb_gym/Manet-v1": "manet_v1",
             "nsb_gym/MoveToGoal-v1": "move_to_goal_v1",
             "nsb_gym/KickToGoal-v1": "kick_to_goal_v1"}


def load(name: str) -> ModuleType:
    """The ``<name>_v0`` module of mission ``name``."""
    if name not in MISSIONS:
        raise ValueError(f"unknown mission {name!r}; expected one of {sorted(MISSIONS)}")
    return importlib.import_module(f"nsb_gym.envs.{name}_v0")


def latest_id(name: str) -> str:
    """The newest revision's Gymnasium id of mission ``name`` (``nsb_gym/Escort-v2``; the v0 id
    if it has none): what the README, the demo and ``nsb-gym record MISSION`` use."""
    load(name)  # the name's check
    gid = MISSIONS[name].rsplit("-v", 1)[0]
    return max((i for i in (*REVISIONS, MISSIONS[name]) if i.rsplit("-v", 1)[0] == gid),
               key=lambda i: int(i.rsplit("-v", 1)[1]))


def load_latest(name: str) -> ModuleType:
    """The newest revision's module of mission ``name`` (e.g. ``escort_v2``, ``vessel_fleet_v1``,
    or ``<name>_v0`` if it has none): what the demo runs."""
    return resolve(latest_id(name))[1]


def resolve(env_id: str) -> tuple[str, ModuleType]:
    """``(mission name, module)`` of an nsb_gym Gymnasium id, a v0 id or a revision
    (``nsb_gym/Escort-v2`` -> ``("escort", nsb_gym.envs.escort_v2)``); a ValueError listing the
    ids otherwise."""
    if env_id in GYM_IDS:
        return GYM_IDS[env_id], load(GYM_IDS[env_id])
    if env_id in REVISIONS:
        return GYM_IDS[env_id.rsplit("-v", 1)[0] + "-v0"], importlib.import_module(
            f"nsb_gym.envs.{REVISIONS[env_id]}")
    import difflib

    ids = sorted(GYM_IDS) + sorted(REVISIONS)
    close = difflib.get_close_matches(str(env_id), ids, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"env: {env_id!r} is not an nsb_gym id{hint}; expected one of {ids}")


def register_all() -> None:
    """Register the centralized Gymnasium ids (idempotent). No ``TimeLimit`` is added: every env
    truncates itself after its variant's ``duration`` (a fixed ``max_episode_steps`` would cut
    a longer variant or a ``duration=`` override short); ``env.spec.max_episode_steps`` is that
    cutoff (:mod:`nsb_gym.envs.core.spec`)."""
    import gymnasium

    for name, gid in MISSIONS.items():
        if gid in gymnasium.registry:
            continue
        gymnasium.register(id=gid, entry_point=f"nsb_gym.envs.{name}_v0:GymEnv",
                           vector_entry_point=f"nsb_gym.envs.{name}_v0:VectorEnv")
    for gid, module in REVISIONS.items():
        if gid not in gymnasium.registry:
            gymnasium.register(id=gid, entry_point=f"nsb_gym.envs.{module}:GymEnv",
                               vector_entry_point=f"nsb_gym.envs.{module}:VectorEnv")
