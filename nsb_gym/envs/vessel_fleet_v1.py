"""Vessel fleet, revision 1: the NSB on a reference fleet, tracked by line of sight (our extension).

``VesselFleet-v0`` keeps the chain of issue 12, the NSB on the measured vessels: it asks sideways
velocities that a vessel turning at 0.44 deg/s cannot give, and misses the thesis' outcome.
``VesselFleet-v1`` reads 5.1.1 and 5.1.3 ("a dynamical path planner", references computed
"considering the vessels as material points") as: the NSB moves a reference fleet of material
points (capped at ``reference_speed``, 1 m/s), each vessel tracks its point by line of sight
(``los_lookahead`` 60 m, ``along_track_gain``) through the adaptive backstepping controller, and
the end-of-mission hold keeps station at the final slots while it faces the current
(``hold_station``). The thesis' Fig. 5.9 runs to 2000 s: so does each episode
(``duration``). Any v0 kwarg still applies (``expert="direct"`` gives the v0 chain back). Same API
as :mod:`nsb_gym.envs.vessel_fleet_v0`; variants ``"fjord"``, ``"obstacle_field"``, ``"hard"``,
``"open_water"``.
"""

from __future__ import annotations

from . import vessel_fleet_v0 as _v0
from .core.api import revision_api

#: the kwargs in which revision 1 differs from revision 0
V1_DEFAULTS = {"expert": "reference", "hold_station": True, "duration": 2000.0}

#: every kwarg over the v0 defaults (what the trainers take with ``--env ..-v0``)
V0_KWARGS = dict(V1_DEFAULTS)

VectorEnv, raw_env, GymEnv, parallel_env, env = revision_api(_v0, V1_DEFAULTS, __name__,
                                                             "vessel_fleet_v1")

__all__ = ["raw_env", "GymEnv", "VectorEnv", "parallel_env", "env", "V1_DEFAULTS", "V0_KWARGS"]
