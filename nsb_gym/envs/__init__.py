"""Environments: Pymunk ground missions as PettingZoo parallel envs and Gymnasium ids.

Modules ``<mission>_v0`` (``barycenter_variance_v0``, ``rigid_formation_v0``,
``circular_formation_v0``, ``escort_v0``) each expose ``parallel_env``, ``env``, ``raw_env`` and
``GymEnv``; :data:`~nsb_gym.envs.registry.MISSIONS` lists them.
"""

from .registry import GYM_IDS, MISSIONS, load

__all__ = ["MISSIONS", "GYM_IDS", "load"]
