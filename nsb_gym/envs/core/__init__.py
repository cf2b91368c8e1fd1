"""Shared environment machinery: Pymunk world, simulation core, the two API adapters, rendering.

A new mission is a :class:`~nsb_gym.envs.core.scenario.Scenario` subclass with its config
dataclass (``envs/missions/<name>.py``) and a ``envs/<name>_v0.py`` module built with
:func:`mission_api`; add it to :data:`nsb_gym.envs.registry.MISSIONS`.
"""

from .centralized import CentralizedEnv
from .config import REALISM_HARD, GroundConfig
from .parallel import NSBParallelEnv
from .scenario import Scenario, Snapshot, StepMetrics

__all__ = ["CentralizedEnv", "NSBParallelEnv", "GroundConfig", "REALISM_HARD", "Scenario",
           "Snapshot", "StepMetrics"]
