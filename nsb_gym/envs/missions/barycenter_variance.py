r"""Mission 1: obstacle avoidance - barycenter - variance (thesis 4.4.2, Figs. 4.5-4.7).

Description
    A platoon of Khepera II robots moves its barycenter to a target while its per-axis variance
    (its spread around the barycenter) tracks a desired value, the robots avoiding each other.

Tasks, highest priority first (3.7)
    1. :class:`~nsb_gym.controllers.ObstacleAvoidance` among the robots (and any point obstacles),
       safe distance 0.12 m (the spacing the thesis observes when sigma_v,d = 0), lambda_o = 0.5;
    2. :class:`~nsb_gym.controllers.Barycenter`, sigma_b,d = [0.80, 1.70] m, Lambda_b = 1;
    3. :class:`~nsb_gym.controllers.AxisVariance` (4.7 in the plane, exact factor 2/n), Lambda_v = 1.

Variants
    ``"fixed"`` (default, Fig. 4.6): 6 robots, sigma_v,d = [0.0180, 0.0180] m^2 (180 cm^2), 40 s.
    ``"schedule"`` (Fig. 4.7): 7 robots, sigma_v,d per axis 0.0300 m^2 for t < 30 s, 0 for
    30-60 s (unreachable: the obstacle task keeps the robots 12 cm apart), 0.0500 m^2 after, 95 s.
    The thesis gives the three levels and the 95 s length, not the switching times: 30 s and 60 s
    are our choice. ``"hard"``: "fixed" with the realism options of :data:`REALISM_HARD`.
    ``"drift"`` (ours, issue 14): "fixed" in a current of 0.05 m/s whose direction is drawn per
    episode (``drift_speed``), which the NSB expert does not model: over 16 seeds it costs the
    expert 1,475 +- 560 of return and all its successes (``benchmarks/model_errors.py``).

Agent features (observation entries 7-10): barycenter error sigma_b,d - sigma_b (2, m) and
variance error sigma_v,d - sigma_v (2, m^2), shared by all agents.

Reward: ``-(|e_b| / 0.1 m + 0.5 |e_v| / 0.01 m^2) - contact_penalty * new contacts``.
Success: |e_b| < 0.03 m and |e_v| < 0.003 m^2 per axis (checked every step; sets ``info["success"]``).
Start: robots uniform in [0.2, 2.0] x [0.2, 1.2] m, 0.2 m apart, random headings.
Arguments: every field of :class:`BarycenterVarianceConfig` (``n_robots``, ``variant``, ``duration``,
gains, targets, ...) and of :class:`~nsb_gym.envs.core.config.GroundConfig`.
Version history: v0, initial release; v1 (issue 24), solid contacts, the stall supervisor and
two braking obstacle levels (each id's kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import AxisVariance, Barycenter
from ..core.scenario import Layout, Scenario, batch_norm, offset_bounds
from ..core.config import GroundConfig
from ..core.fields import box, pair, point, points, positive, real, timed
from ..core.geometry import norm, obstacle_violation, sample_positions
from ..core.supervisor import ObstacleLevels

__all__ = ["BarycenterVarianceConfig", "BarycenterVarianceScenario"]


@dataclass(frozen=True)
class BarycenterVarianceConfig(GroundConfig):
    """Mission 1 parameters (thesis defaults; m, m^2, s)."""

    VARIANTS = ("fixed", "schedule", "hard", "drift")
    RULES = dict(barycenter=point(), variance=pair(real(0.0)),
                 schedule=timed(real(0.0), nonempty=True), safe_distance=positive(),
                 gain_obstacle=positive(), gain_barycenter=positive(), gain_variance=positive(),
                 start_box=box(), obstacles=points(), success_barycenter=positive(),
                 success_variance=positive())
    barycenter: tuple = (0.80, 1.70)  # m, sigma_b,d
    variance: tuple = (0.0180, 0.0180)  # m^2, sigma_v,d ("fixed")
    schedule: tuple = ((0.0, 0.0300), (30.0, 0.0), (60.0, 0.0500))  # (start s, m^2 per axis)
    safe_distance: float = 0.12  # m
    gain_obstacle: float = 0.5
    gain_barycenter: float = 1.0
    gain_variance: float = 1.0
    start_box: tuple = (0.2, 0.2, 2.0, 1.2)  # m
    obstacles: tuple = ()  # extra point obstacles ((x, y), ...) m
    success_barycenter: float = 0.03  # m
    success_variance: float = 0.003  # m^2


class BarycenterVarianceScenario(Scenario):
    """Mission 1 hooks on a batch of B environments (see the module docstring)."""

    name = "barycenter_variance"
    config_cls = BarycenterVarianceConfig
    variant_defaults = {"fixed": {}, "schedule": {"n_robots": 7, "duration": 95.0}, "hard": {},
                        "drift": {"drift_speed": 0.05}}
    n_features = 4
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("barycenter_error", 2), ("variance_error", 2))
    reward_weights = {"barycenter": 1.0, "variance": 0.5}
    error_scales = {"barycenter": 0.1, "variance": 0.01}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        self.levels = ObstacleLevels(cfg, points=np.asarray(cfg.obstacles, float).reshape(-1, 2))
        self.barycenter = Barycenter(gain=cfg.gain_barycenter)
        self.variance = AxisVariance(gain=cfg.gain_variance)
        self.sigma_b = np.asarray(cfg.barycenter, float)
        self._box = self._start_box()
        self._levels = np.array([v for _, v in cfg.schedule], float)
        self._starts = np.array([t for t, _ in cfg.schedule], float)

    def layout(self):
        pts = np.asarray(self.cfg.obstacles, float).reshape(-1, 2)
        return Layout(self.arena(), points=pts, point_radius=0.02 if pts.shape[0] else 0.0)

    def _start_box(self):
        box = self.cfg.start_box
        area = (box[2] - box[0]) * (box[3] - box[1])
        s = max(1.0, np.sqrt(self.cfg.n_robots * 0.1 / area)) if self.cfg.n_robots > 10 else 1.0
        return (box[0], box[1], box[0] + (box[2] - box[0]) * s, box[1] + (box[3] - box[1]) * s)

    def arena(self):
        """Walls: the configured arena, enlarged to hold a large platoon's start box."""
        a, b = self.cfg.arena, self._box
        return (min(a[0], b[0] - 0.2), min(a[1], b[1] - 0.2), max(a[2], b[2] + 0.2),
                max(a[3], b[3] + 0.2))

    def start_box(self):
        """Start box; for more than 10 robots it grows to keep about 0.1 m^2 per robot."""
        return self._box

    def initial_state(self, rng):
        cfg = self.cfg
        p = sample_positions(rng, cfg.n_robots, self._box, 0.2)
        return p, rng.uniform(-np.pi, np.pi, cfg.n_robots), None

    def sigma_v(self, t: np.ndarray) -> np.ndarray:
        """Desired per-axis variance (B, 2) m^2 at the envs' times ``t`` (B,)."""
        if self.cfg.variant != "schedule":
            return np.broadcast_to(np.asarray(self.cfg.variance, float), (t.shape[0], 2))
        # the last level whose start is <= t (the first level before every start)
        k = np.maximum(np.searchsorted(self._starts, t, side="right") - 1, 0)
        return np.repeat(self._levels[k][:, None], 2, axis=1)

    def stack(self, snap):
        return self.levels.rows() + [(self.barycenter, self.sigma_b),
                                     (self.variance, self.sigma_v(snap.time))]

    def _e(self, snap):
        return self.per_snapshot(snap, self._errors_of)

    def _errors_of(self, snap):
        p, a = snap.positions, snap.alive
        return (self.sigma_b - self.barycenter.value(p, alive=a),
                self.sigma_v(snap.time) - self.variance.value(p, alive=a))

    def errors(self, snap):
        eb, ev = self._e(snap)
        return {"obstacle": self.obstacle_violation(snap), "barycenter": batch_norm(eb),
                "variance": batch_norm(ev)}

    def feature_bounds(self, box):
        """sigma_b,d - sigma_b with the barycenter in ``box``; sigma_v,d - sigma_v with each axis'
        variance in [0, w^2 / 4] (w: the box's width on that axis) and sigma_v,d among the
        config's levels (``variance``, ``schedule``)."""
        lo, hi = super().feature_bounds(box)
        if box is None:
            return lo, hi
        lo[:2], hi[:2] = offset_bounds(self.sigma_b, self.sigma_b, box)
        w = np.array([box[2] - box[0], box[3] - box[1]])
        levels = np.concatenate([np.asarray(self.cfg.variance, float).ravel(), self._levels])
        lo[2:4], hi[2:4] = levels.min() - w * w / 4.0, levels.max()
        return lo, hi

    def agent_features(self, snap):
        eb, ev = self._e(snap)
        return self.pack_features(snap, eb, ev)

    def success(self, m):
        return (m.errors["barycenter"] < self.cfg.success_barycenter) & \
            (m.errors["variance"] < self.cfg.success_variance * np.sqrt(2))

    def draw_extras(self, b):
        return {"target": self.sigma_b, "legend": {"target": "barycenter goal"}}
