"""Safety-Gymnasium's step convention on any nsb_gym env: ``step`` returns a 6-tuple.

Safe-RL libraries (Safety-Gymnasium, OmniSafe) expect ``obs, reward, cost, terminated, truncated,
info = env.step(action)``. The cost is the env's own ``info["cost"]`` (the per-step sum of the
constraint indicators of :mod:`nsb_gym.envs.core.cost`), whose breakdown stays in ``info``
(``cost_contact``, ``cost_intrusion``, ``cost_connectivity``). ``reset`` is unchanged.

* :class:`SafetyGymnasiumWrapper`: a Gymnasium env (``gym.make("nsb_gym/...")``, also over the
  residual wrapper); ``cost`` a float.
* :class:`SafetyGymnasiumVectorWrapper`: a vector env (``gym.make_vec``); ``cost`` a (B,) array.
  Autoreset: with ``NEXT_STEP`` (the default) the reset step costs 0, like its reward; with
  ``SAME_STEP`` an env that ended reports the cost of the step it took (``info["final_info"]``,
  since ``info`` then holds the reset's).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

__all__ = ["SafetyGymnasiumWrapper", "SafetyGymnasiumVectorWrapper"]


def _cost_of(info: dict, where: str) -> Any:
    if "cost" not in info:
        raise KeyError(f"{where}: the wrapped env's info has no 'cost' entry; "
                       "wrap an nsb_gym env (or one whose info carries a per-step 'cost')")
    return info["cost"]


class SafetyGymnasiumWrapper(gym.Wrapper):
    """``step`` -> ``(obs, reward, cost, terminated, truncated, info)``, cost = ``info["cost"]``."""

    # the 6-tuple is Safety-Gymnasium's convention, deliberately not gym.Env.step's 5-tuple
    def step(  # type: ignore[override]
        self, action: Any
    ) -> tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]:
        """One step; the 6-tuple of Safety-Gymnasium."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, float(_cost_of(info, "SafetyGymnasiumWrapper")), terminated, truncated, info


class SafetyGymnasiumVectorWrapper(VectorWrapper):
    """Vector form: ``cost`` is the (B,) array of the step's costs."""

    # the 6-tuple is Safety-Gymnasium's convention, deliberately not VectorEnv.step's 5-tuple
    def step(  # type: ignore[override]
        self, actions: Any
    ) -> tuple[Any, Any, np.ndarray, Any, Any, dict[str, Any]]:
        """One step of the B envs; the 6-tuple with a (B,) cost."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        cost = np.array(_cost_of(info, "SafetyGymnasiumVectorWrapper"), dtype=np.float64, copy=True)
        final = info.get("final_info")
        if final is not None and "cost" in final:  # same-step autoreset: the ended step's cost
            done = np.asarray(info.get("_final_info", np.zeros(cost.shape, bool)), dtype=bool)
            cost[done] = np.asarray(final["cost"], dtype=np.float64)[done]
        return obs, reward, cost, terminated, truncated, info
