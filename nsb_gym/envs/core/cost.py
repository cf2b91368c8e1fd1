"""Per-step safety costs, the safe-RL convention of Safety-Gymnasium and OmniSafe.

Every env's ``info`` carries ``info["cost"]``, the step's total cost, and one ``cost_<name>``
entry per constraint (Safety-Gymnasium's flat ``cost_hazards`` style), each an indicator of
the step (0.0 or 1.0), so an episode's cost is the number of steps a constraint was violated:

* ``cost_contact``: a physical contact began during the step (robot-robot, robot-obstacle,
  robot-ball, robot-wall; ``info["new_contacts"] > 0``);
* ``cost_intrusion``: after the step, a robot is inside the obstacle-avoidance safety distance
  ``d`` of an obstacle or of another robot (the obstacle task's error ``task_errors["obstacle"]``
  of (4.5)-(4.6) is positive; the true state, not the measured one);
* ``cost_connectivity`` (MANET only): the base-to-robot chain of antennas is broken
  (``info["connected"]`` false; 5.2).

``info["cost"]`` is their sum. Formation loss is not a cost yet. The same entries, as (B,)
arrays, are in the batched env's infos. :class:`nsb_gym.wrappers.SafetyGymnasiumWrapper` turns
``step`` into Safety-Gymnasium's 6-tuple ``(obs, reward, cost, terminated, truncated, info)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["COST_TERMS", "step_costs"]

#: constraint name -> what it measures (the ``cost_<name>`` entries of ``info``)
COST_TERMS = {
    "contact": "a contact began during the step",
    "intrusion": "a robot inside the obstacle task's safety distance d (obstacle or robot)",
    "connectivity": "the MANET chain from the base to the robot is broken",
}


def step_costs(new_contacts, obstacle_violation, connected=None) -> dict:
    """The step's cost entries from its metrics (scalars for one env, (B,) arrays for a batch).

    Args:
        new_contacts: contacts begun during the step, int or (B,).
        obstacle_violation: the obstacle task's error (largest intrusion into d, m), or (B,).
        connected: the MANET's chain state, bool or (B,); None for the other missions.

    Returns:
        ``{"cost": total, "cost_contact": ..., "cost_intrusion": ...[, "cost_connectivity": ...]}``,
        Python floats for scalar inputs, float64 (B,) arrays for arrays.
    """
    scalar = np.ndim(new_contacts) == 0
    terms = {"cost_contact": np.asarray(new_contacts) > 0,
             "cost_intrusion": np.asarray(obstacle_violation) > 0.0}
    if connected is not None:
        terms["cost_connectivity"] = ~np.asarray(connected, dtype=bool)
    costs = {k: v.astype(np.float64) for k, v in terms.items()}
    out: dict[str, Any] = {"cost": sum(costs.values()), **costs}
    if scalar:
        return {k: float(v) for k, v in out.items()}
    return out
