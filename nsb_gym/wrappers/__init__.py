"""Wrappers: residual NSB actions (Gymnasium and PettingZoo), the SB3 adapters, and
Safety-Gymnasium's 6-tuple ``step`` (:mod:`nsb_gym.wrappers.safety`).

``SharedPolicyVecEnv`` (PettingZoo envs, one entry per agent) and ``BatchedVecEnv`` (the native
batched env, centralized or one entry per robot) need the ``train`` extra (stable-baselines3)
and are imported on first use.
"""

from typing import Any

from .residual import (
    PROJECTIONS,
    SATURATIONS,
    ResidualBatchCore,
    ResidualCore,
    ResidualNSB,
    ResidualNSBParallel,
    ResidualNSBVector,
)
from .safety import SafetyGymnasiumVectorWrapper, SafetyGymnasiumWrapper

__all__ = ["ResidualNSB", "ResidualNSBParallel", "ResidualNSBVector", "ResidualCore",
           "ResidualBatchCore", "SharedPolicyVecEnv",
           "BatchedVecEnv", "PROJECTIONS", "SATURATIONS", "SafetyGymnasiumWrapper",
           "SafetyGymnasiumVectorWrapper"]


def __getattr__(name: str) -> Any:
    if name in ("SharedPolicyVecEnv", "BatchedVecEnv"):
        from .._extras import require

        require("train", f"nsb_gym.wrappers.{name}")
        from . import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module 'nsb_gym.wrappers' has no attribute {name!r}")
