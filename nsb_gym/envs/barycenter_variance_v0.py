"""Mission 1, obstacle - barycenter - variance (thesis 4.4.2); see
:mod:`nsb_gym.envs.missions.barycenter_variance` for the mission card.

``parallel_env(**kwargs)`` (PettingZoo parallel), ``env(**kwargs)`` (AEC), ``raw_env`` (the parallel
class) and ``GymEnv`` (centralized Gymnasium class, id ``nsb_gym/BarycenterVariance-v0``).
"""

from pettingzoo.utils.conversions import aec_wrapper_fn

from .core import CentralizedEnv, NSBParallelEnv
from .missions.barycenter_variance import BarycenterVarianceScenario


class raw_env(NSBParallelEnv):  # noqa: N801 - PettingZoo naming convention
    """PettingZoo parallel env of mission 1."""

    scenario_cls = BarycenterVarianceScenario


class GymEnv(CentralizedEnv):
    """Centralized Gymnasium env of mission 1."""

    scenario_cls = BarycenterVarianceScenario


def parallel_env(**kwargs) -> raw_env:
    """Mission 1 as a PettingZoo ``ParallelEnv``."""
    return raw_env(**kwargs)


env = aec_wrapper_fn(parallel_env)
