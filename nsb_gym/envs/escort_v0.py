"""Mission 4, escort / entrapment of a target (thesis 4.1.6, 4.4.5).

Mission card: :mod:`nsb_gym.envs.missions.escort`. ``parallel_env(**kwargs)`` (PettingZoo parallel),
``env(**kwargs)`` (AEC conversion), ``raw_env`` (the parallel class) and ``GymEnv`` (the
centralized Gymnasium class).
"""

from .core.api import mission_api
from .missions.escort import EscortScenario

raw_env, GymEnv, parallel_env, env = mission_api(EscortScenario, __name__)

__all__ = ["raw_env", "GymEnv", "parallel_env", "env"]
