r"""The single-robot pieces of chapter 3: the advancing-direction rule (3.4.2) and the kick (3.5).

Pure NumPy, as the rest of :mod:`nsb_gym.controllers`; every function takes one configuration
``(..., 2)`` or a batch with leading axes and broadcasts.

* :func:`in_advancing_direction`, the activation rule of the obstacle-avoidance task of 3.4.2:
  "the obstacle-avoidance task becomes active when the obstacle is closer than 10 cm to the
  vehicle and it lies in its advancing direction". The distance half is
  :class:`~nsb_gym.controllers.ObstacleAvoidance`'s ``activation_range``; this is the other
  half: the obstacle lies in the advancing direction ``a`` when :math:`(p_o - p)^T a > 0` (the
  half plane ahead). The missions take ``a`` as the direction of the move-to-goal velocity
  :math:`\Lambda_2 (p_g - p)`, the way the robot would advance if there were no obstacle (ours:
  the thesis does not say which direction it means; the heading of a robot sliding around the
  obstacle is tangent to the circle, so the heading would switch the task on and off there).
* :func:`kick_velocity`, the execute-kick task c of 3.5:

  .. math::
      v_c = \lambda_{c,1} d_g \,\mathrm{sign}(\Delta\theta)\, r_g^\perp
            + \lambda_{c,2}\, e^{-\Delta\theta^2 / \alpha}\, r_g ,

  :math:`r_g` the unit ball-to-goal vector, :math:`r_g^\perp` it turned by +90 deg, :math:`d_g`
  the vehicle's distance from the ball-goal line and :math:`\Delta\theta` the angle from
  :math:`r_g` to the vehicle-to-ball direction (signs ours, chosen so that the first term steers
  the vehicle onto the line: the thesis prints no convention). The second term drives along
  :math:`r_g` at full speed when the vehicle is behind the ball, and fades as the ball is seen
  off the line, so a vehicle beside the ball does not sideswipe it.
* :func:`kick_target`, the prepare-kick target "at a proper distance from the ball along the
  ball-goal direction": :math:`p_b - k\, r_g`.
* :class:`ExecuteKick`, the J = I task (task c has two degrees of freedom: "its null space is the
  null set") that carries task b (move to goal) or task c (the kick) in a batch where each env's
  supervisor picks one (see the class).
"""

from __future__ import annotations

import numpy as np

from .tasks import MoveToGoal

__all__ = ["in_advancing_direction", "kick_geometry", "kick_velocity", "kick_target",
           "ExecuteKick"]


def in_advancing_direction(p, obstacle, direction) -> np.ndarray:
    r"""Whether ``obstacle`` lies in the advancing ``direction`` of a vehicle at ``p`` (3.4.2).

    :math:`(p_o - p)^T a > 0`. Shapes (..., 2) broadcast; returns (...) bool. A zero direction
    (a vehicle that does not advance) sees nothing ahead.
    """
    p, o, a = (np.asarray(x, dtype=np.float64) for x in (p, obstacle, direction))
    d = o - p
    return d[..., 0] * a[..., 0] + d[..., 1] * a[..., 1] > 0.0


def _unit(v):
    n = np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])
    return np.divide(v, n[..., None], out=np.zeros_like(v), where=n[..., None] > 0), n


def kick_geometry(p, ball, goal):
    r"""The geometry of the execute-kick task (3.5): ``(r_g, r_perp, d_g, dtheta)``.

    ``r_g`` (..., 2) the unit ball-to-goal vector, ``r_perp`` it turned by +90 deg, ``d_g`` (...)
    m the distance of ``p`` from the line through the ball and the goal, ``dtheta`` (...) rad in
    (-pi, pi] the angle from ``r_g`` to the vehicle-to-ball direction (0: the vehicle is behind
    the ball on the line; its sign is the side of the line the vehicle is on, negative on the
    ``r_perp`` side). A ball on the goal or a vehicle on the ball gives a zero ``r_g`` or a
    zero angle, never NaN.
    """
    p, b, g = (np.asarray(x, dtype=np.float64) for x in (p, ball, goal))
    r_g, _ = _unit(g - b + 0.0 * p)
    r_perp = np.stack([-r_g[..., 1], r_g[..., 0]], axis=-1)
    u = b - p
    cross = r_g[..., 0] * u[..., 1] - r_g[..., 1] * u[..., 0]
    dot = r_g[..., 0] * u[..., 0] + r_g[..., 1] * u[..., 1]
    dtheta = np.arctan2(cross, dot)
    return r_g, r_perp, np.abs(cross), dtheta


def kick_velocity(p, ball, goal, gain_line: float = 3.0, gain_kick: float = 0.30,
                  alpha: float = 0.8) -> np.ndarray:
    r"""The execute-kick velocity :math:`v_c` of 3.5 (m/s), (..., 2); see the module docstring.

    Args:
        p: vehicle positions (..., 2) m.
        ball: ball positions (..., 2) m (broadcast).
        goal: goal points (..., 2) m (broadcast).
        gain_line: :math:`\lambda_{c,1}` (1/s), thesis 3.
        gain_kick: :math:`\lambda_{c,2}` (m/s); the thesis' 30 is in cm/s (its Khepera units),
            0.30 m/s.
        alpha: :math:`\alpha` (rad^2), thesis 0.8.
    """
    if not (gain_line >= 0 and gain_kick >= 0 and alpha > 0):
        raise ValueError(f"kick_velocity: expected gain_line >= 0, gain_kick >= 0 and alpha > 0, "
                         f"got {gain_line}, {gain_kick}, {alpha}")
    r_g, r_perp, d_g, dth = kick_geometry(p, ball, goal)
    side = gain_line * d_g * np.sign(dth)
    along = gain_kick * np.exp(-dth * dth / alpha)
    return side[..., None] * r_perp + along[..., None] * r_g


def kick_target(ball, goal, distance: float) -> np.ndarray:
    r"""The prepare-kick target :math:`p_b - k\, r_g` (..., 2) m (3.5).

    ``distance`` k m behind the ball on the ball-goal line.
    """
    b = np.asarray(ball, dtype=np.float64)
    r_g, _ = _unit(np.asarray(goal, dtype=np.float64) - b)
    return b - float(distance) * r_g


class ExecuteKick(MoveToGoal):
    r"""Move to goal (task b) or execute kick (task c) of 3.5, per env.

    :math:`\sigma = p`, :math:`J = I`, :math:`v = \dot\sigma_d + \Lambda (\sigma_d - p)`.

    Task b is :class:`~nsb_gym.controllers.MoveToGoal` (``sigma_d`` the goal, no feed-forward).
    Task c is the velocity law :func:`kick_velocity`; as a J = I task (its null space is empty,
    3.5) it is ``sigma_d = p`` with :math:`\dot\sigma_d = v_c`, so that :math:`v = v_c`. One
    task object carries both, so a batch whose envs are in different supervisor states shares
    one stack. ``kicking`` ((B,) bool or None) marks the envs in task c: the layered baseline
    (3.1.1), which runs a task only while its error is not zero, runs task c there whatever its
    (zero) error. The rows, Jacobian and projections are MoveToGoal's.
    """

    def __init__(self, gain=1.0, **kwargs):
        super().__init__(gain, **kwargs)
        self.kicking = None

    def _active_vehicles(self, p, e, tolerance):
        on = super()._active_vehicles(p, e, tolerance)
        if self.kicking is not None:
            k = np.asarray(self.kicking, dtype=bool).reshape(-1)
            if k.size != 1:
                raise ValueError(f"kicking: a single configuration takes one flag, got {k.size}")
            on = on | bool(k[0])
        return on

    def _active_vehicles_b(self, s, e, tolerance):
        on = super()._active_vehicles_b(s, e, tolerance)
        if self.kicking is not None:
            on = on | (np.asarray(self.kicking, dtype=bool).reshape(-1, 1) & s.alive)
        return on
