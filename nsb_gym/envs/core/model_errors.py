"""Model errors the NSB expert does not model (issue 14): a current and actuator gains.

Both single and batched sims use these, so that env b of a batch replays the single env seeded
the same way: :func:`draw` takes one env's generator right after its initial state (and draws
nothing when both errors are off), :func:`drift_velocity` is the current at given times.
"""

from __future__ import annotations

import numpy as np

__all__ = ["draw", "drift_velocity", "lag", "apply"]


def draw(cfg, rng: np.random.Generator, n: int):
    """One episode's current direction (rad) and per-robot gains (n,), from ``rng``: the angle
    first (if ``drift_speed`` > 0), then the gains (if ``gain_spread`` > 0)."""
    angle = float(rng.uniform(0.0, 2.0 * np.pi)) if cfg.drift_speed > 0 else 0.0
    s = cfg.gain_spread
    gains = rng.uniform(1.0 - s, 1.0 + s, n) if s > 0 else np.ones(n)
    return angle, gains


def drift_velocity(cfg, angle, times):
    """The current (..., 2) m/s at ``times`` (...) s for the episode's ``angle`` (broadcast)."""
    t = np.asarray(times, float)
    a = np.asarray(angle, float) + (np.zeros_like(t) if cfg.drift_period is None
                                    else 2.0 * np.pi * t / cfg.drift_period)
    return cfg.drift_speed * np.stack([np.cos(a), np.sin(a)], axis=-1)


def lag(cfg, dt, vel, omega, state_v, state_w):
    """``velocity_lag``: the sub-step velocities (k, ..., 2) and rates (k, ...) after a
    first-order lag from the applied ``state_v`` (..., 2), ``state_w`` (...); returns them and the
    new state (the last sub-step's)."""
    a = 1.0 - np.exp(-dt / cfg.velocity_lag)
    out_v, out_w = np.empty_like(vel), np.empty_like(omega)
    v, w = state_v, state_w
    for s in range(vel.shape[0]):
        v = v + a * (vel[s] - v)
        w = w + a * (omega[s] - w)
        out_v[s], out_w[s] = v, w
    return out_v, out_w, v, w


def apply(cfg, dt, vel, omega, times, angle, gains, lag_v, lag_w):
    """The model errors on one period's sub-step velocities (k, ..., 2) and rates (k, ...), in
    order: ``velocity_lag`` from the state ``lag_v`` (..., 2), ``lag_w`` (...), then the gains
    (...) and the current at ``times`` (k, envs...) for the episode's ``angle``. The same for
    the single sim (robots (na,)) and the batched one (envs x slots (B, n)). Returns
    (vel, omega, lag_v, lag_w), the lag state unchanged without ``velocity_lag``."""
    if cfg.velocity_lag > 0:
        vel, omega, lag_v, lag_w = lag(cfg, dt, vel, omega, lag_v, lag_w)
    if cfg.gain_spread > 0:
        vel, omega = vel * gains[..., None], omega * gains
    if cfg.drift_speed > 0:
        vel = vel + drift_velocity(cfg, angle, times)[..., None, :]
    return vel, omega, lag_v, lag_w
