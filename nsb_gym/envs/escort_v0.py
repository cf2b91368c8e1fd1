"""Mission 4, escort / entrapment of a target (thesis 4.1.6, 4.4.5).

Mission card: :mod:`nsb_gym.envs.missions.escort`. ``parallel_env(**kwargs)`` (PettingZoo parallel),
``env(**kwargs)`` (AEC conversion), ``raw_env`` (the parallel class), ``GymEnv`` (the
centralized Gymnasium class) and ``VectorEnv`` (the native batched Gymnasium class,
``gym.make_vec``).
"""

from .core.api import mission_api, vector_api
from .missions.escort import EscortBatch, EscortScenario

raw_env, GymEnv, parallel_env, env = mission_api(EscortScenario, __name__)
VectorEnv = vector_api(EscortBatch, __name__)

__all__ = ["raw_env", "GymEnv", "VectorEnv", "parallel_env", "env"]
