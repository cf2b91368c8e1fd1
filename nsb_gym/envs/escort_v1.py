"""Mission 4, escort, revision 1: the escape window kept by the ``Sides`` task (our extension).

``Escort-v0`` keeps the thesis' literal formulation, the perimeter task (4.20-4.23), which is
extremal at the regular polygon: its gradient vanishes there, and the sides settle within 2 cm of
the window l on none of 48 seeds. ``Escort-v1`` is the same mission with ``window_task="sides"``
by default (one row per side, sigma_i = |p_i - p_prev(i)|, desired l): every side within 2 cm of
l within 5.4 s of every event on 48 of 48 seeds, without contacts
(``benchmarks/escort_window.py``). Any v0 kwarg still applies (``window_task="perimeter"`` gives
v0 back). Same API as :mod:`nsb_gym.envs.escort_v0`.
"""

from __future__ import annotations

from . import escort_v0 as _v0
from .core.api import revision_api

#: the kwargs in which revision 1 differs from revision 0
V1_DEFAULTS = {"window_task": "sides"}

#: every kwarg over the v0 defaults (what the trainers take with ``--env ..-v0``)
V0_KWARGS = dict(V1_DEFAULTS)

VectorEnv, raw_env, GymEnv, parallel_env, env = revision_api(_v0, V1_DEFAULTS, __name__,
                                                             "escort_v1")

__all__ = ["raw_env", "GymEnv", "VectorEnv", "parallel_env", "env", "V1_DEFAULTS", "V0_KWARGS"]
