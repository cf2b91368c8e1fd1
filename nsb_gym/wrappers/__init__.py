"""Wrappers: residual NSB actions (Gymnasium and PettingZoo) and the SB3 shared-policy adapter.

``SharedPolicyVecEnv`` needs the ``train`` extra (stable-baselines3) and is imported on first use.
"""

from .residual import PROJECTIONS, SATURATIONS, ResidualCore, ResidualNSB, ResidualNSBParallel

__all__ = ["ResidualNSB", "ResidualNSBParallel", "ResidualCore", "SharedPolicyVecEnv",
           "PROJECTIONS", "SATURATIONS"]


def __getattr__(name):
    if name == "SharedPolicyVecEnv":
        from .sb3 import SharedPolicyVecEnv

        return SharedPolicyVecEnv
    raise AttributeError(f"module 'nsb_gym.wrappers' has no attribute {name!r}")
