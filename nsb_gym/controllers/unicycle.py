r"""Low-level control of a differential-drive (unicycle) robot: Khepera II (thesis 2.7-2.8, 4.4.1).

NSB outputs a planar velocity reference :math:`u \in R^2` per robot; a unicycle can only move along
its heading. The heading controller used here is the *point-offset* (near-identity) static
feedback linearization of Oriolo, De Luca and Vendittelli (thesis ref. [95], the controller the
thesis derives its own from): a point B at distance ``b`` ahead of the wheel axle is controlled as
a holonomic point,

.. math::
    \begin{bmatrix} v \\ \omega \end{bmatrix} =
    \begin{bmatrix} \cos\theta & \sin\theta \\ -\sin\theta / b & \cos\theta / b \end{bmatrix} u ,

so the robot centre moves with :math:`v` along the heading and turns towards ``u`` at a rate set by
``b`` (smaller ``b``: closer to holonomic, faster turning). Then (2.7-2.8) the wheel speeds are
:math:`v_{R,L} = v \pm \omega L / 2` and the commands are saturated at the platform limits
(0.40 m/s and 180 deg/s in the multi-robot experiments) with the direction of ``(v, omega)`` kept.
Optional encoder quantization (about 0.8 cm/s and 9 deg/s on the Khepera II) rounds ``v`` and
``omega`` to the grid.

Everything is a pure vectorized NumPy function; no physics engine is involved.
"""

from __future__ import annotations

import numpy as np

__all__ = ["KHEPERA", "UnicycleLimits", "point_offset_control", "saturate_unicycle", "quantize",
           "wheel_speeds", "unicycle_velocity"]


class UnicycleLimits:
    """Platform limits of a differential-drive robot (SI units).

    Attributes:
        max_speed: linear speed saturation, m/s.
        max_turn_rate: angular speed saturation, rad/s.
        wheel_base: distance between the wheels L, m.
        speed_quantum: linear speed encoder quantization, m/s.
        turn_quantum: angular speed encoder quantization, rad/s.
    """

    __slots__ = ("max_speed", "max_turn_rate", "wheel_base", "speed_quantum", "turn_quantum")

    def __init__(self, max_speed=0.40, max_turn_rate=np.pi, wheel_base=0.053, speed_quantum=0.008,
                 turn_quantum=np.deg2rad(9.0)):
        self.max_speed = float(max_speed)
        self.max_turn_rate = float(max_turn_rate)
        self.wheel_base = float(wheel_base)
        self.speed_quantum = float(speed_quantum)
        self.turn_quantum = float(turn_quantum)


#: Khepera II in the multi-robot experiments of 4.4.1
KHEPERA = UnicycleLimits()


def point_offset_control(u, theta, offset):
    """Point-offset heading control (ref. [95]): planar reference ``u`` (n, 2) m/s and headings
    ``theta`` (n,) rad to linear ``v`` (n,) m/s and angular ``omega`` (n,) rad/s; ``offset`` b > 0 m.
    Leading batch axes broadcast: ``u`` (..., n, 2) with ``theta`` (..., n)."""
    c, s = np.cos(theta), np.sin(theta)
    v = c * u[..., 0] + s * u[..., 1]
    omega = (c * u[..., 1] - s * u[..., 0]) / offset
    return v, omega


def saturate_unicycle(v, omega, max_speed, max_turn_rate):
    """Scale each robot's ``(v, omega)`` by one factor so |v| <= max_speed, |omega| <= max_turn_rate.

    Keeping the ratio keeps the curvature of the commanded path.
    """
    k = np.maximum.reduce([np.ones_like(v), np.abs(v) / max_speed, np.abs(omega) / max_turn_rate])
    return v / k, omega / k


def quantize(x, quantum):
    """Round to the encoder grid ``quantum`` (0 disables)."""
    return x if quantum <= 0 else np.round(x / quantum) * quantum


def wheel_speeds(v, omega, wheel_base):
    """Right and left wheel speeds (2.7-2.8): v_R = v + omega L / 2, v_L = v - omega L / 2 (m/s)."""
    half = 0.5 * wheel_base * omega
    return v + half, v - half


def unicycle_velocity(v, omega, theta):
    """World-frame velocity (n, 2) of the robot centre for linear speed ``v`` along heading ``theta``."""
    return np.stack([v * np.cos(theta), v * np.sin(theta)], axis=1)
