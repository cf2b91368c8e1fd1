"""nsb_gym: the Null-Space-based Behavioral missions of Arrichiello (2006) as Gymnasium and
PettingZoo environments.

Importing the package registers the centralized Gymnasium ids (``nsb_gym/RigidFormation-v0``,
...). The NSB maths lives in :mod:`nsb_gym.controllers` (pure NumPy), the environments in
:mod:`nsb_gym.envs`.
"""

from .envs.registry import GYM_IDS, MISSIONS, register_all

__version__ = "0.1.0"
__all__ = ["MISSIONS", "GYM_IDS", "__version__"]

register_all()
