r"""Mission 2: obstacle avoidance - barycenter - rigid formation (thesis 4.4.3, Figs. 4.8-4.13).

Description
    The robots move their barycenter to a target and take places in a line around it.

Tasks, highest priority first
    1. :class:`~nsb_gym.controllers.ObstacleAvoidance` (robots, segments, ball), lambda_o, as
       ``obstacle_levels`` = 2 levels: each robot's closest obstacle, then its second closest
       (thesis 4.1.7: closest first), with braking rows (robots inside 0.30 m, segments inside
       0.20 m; see :mod:`nsb_gym.envs.core.supervisor`);
    2. :class:`~nsb_gym.controllers.Barycenter`, Lambda_b = I2;
    3. :class:`~nsb_gym.controllers.RigidFormation` (offsets of a line), Lambda_f.

Variants
    ``"open"`` (default, Fig. 4.9): 5 robots from a random start, sigma_b,d = [0.60, 0.70] m, a
    line rotated -25 deg with 0.30 m spacing; at t = 50 s the robots invert their places in the
    line (robot i takes the slot of robot n-1-i), barycenter unchanged. Lambda_f = I10,
    lambda_o = 0.5, safe distance 0.16 m; 100 s.
    ``"static_obstacles"`` (Figs. 4.10-4.11): the same with two segment obstacles on the way
    (their coordinates are not printed in the thesis; ours put them between the start box and the
    line).
    ``"dynamic_obstacle"`` (Figs. 4.12-4.13): 6 robots start in a line rotated 65 deg, spacing
    0.30 m, sigma_b,d = [0.75, 0.90] m, and hold it while the ball, pushed along a straight
    scripted path at 0.15 m/s from t = 3 s, crosses the formation. Safe distance 0.20 m between
    robots and 0.35 m from the ball; Lambda_f = 2 I12, lambda_o = 1; 40 s.
    ``"hard"``: "open" with the realism options of :data:`REALISM_HARD`.
    ``"drift"`` (ours, issue 14): "open" in a current of 0.05 m/s whose direction is drawn per
    episode (``drift_speed``), a model error the NSB expert does not model: over 16 seeds it
    costs the expert 698 +- 293 of return and all its successes (88 % -> 0 %;
    ``benchmarks/model_errors.py``).

Obstacle supervisor (our choice, as in mission 3; the thesis reports the missions "avoiding the
collisions" but not how its supervisor got there). With the literal rule (one closest obstacle
per robot, active only inside d: the kwargs :data:`LITERAL_OBSTACLE_RULE`) robots touch when one
enters the safety circle of its second-closest neighbour, which nothing stops, mostly while they
cross at the 50 s inversion: over seeds 0-47, contacts in 11 seeds of "open", 20 of
"static_obstacles" and 44 of "hard" (command delay and packet loss). The two braking levels remove
them but pay in the noise-free variants: a few seeds stall in the symmetric local minimum of
4.1.7 (two robots meeting head-on, or one wedged between two) that the thesis says noise resolves.
``python benchmarks/fidelity.py --mission rigid_formation [--variant V]`` prints both rules.

Inversion transient (issue 16): the barycenter leaves sigma_b,d by 11.8 cm (median over seeds
0-47, max 19.3) between the 50 s switch and the formation's return under 0.05 m, where the thesis
reports it kept low. Mostly the obstacle rows: the nested composition (3.7) projects the
formation's zero-mean velocity by the obstacle rows' N_1, which gives it a mean (up to 0.24 m/s).
Without obstacle rows it is 3.0 cm (the unicycle; holonomic 0.1 cm). With
``expert_saturation="uniform"`` it is 2.2 cm without obstacle rows but 13.4 cm with them.
``python benchmarks/inversion_transient.py`` prints the table per source.

Agent features (entries 7-10): barycenter error (2, m, shared) and the agent's own formation
error, its slot offset minus its offset from the barycenter (2, m).

Reward: ``-(|e_b| / 0.1 + 0.5 |e_f| / 0.3) - contact_penalty * new contacts``; with
``agent_reward=True`` agent i's own reward (PettingZoo, and ``info["agent_rewards"]``) has
``sqrt(n) |e_f,i|`` in place of ``|e_f|``.
Success: |e_b| < 0.03 m and |e_f| < 0.05 m.
Version history: v0, initial release; v1 (issue 24), solid contacts and the stall supervisor
(each id's kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import Barycenter, RigidFormation
from ..core.scenario import Layout, Scenario, batch_norm, offset_bounds
from ..core.config import GroundConfig
from ..core.fields import box, optional, pair, point, positive, real, rule, segments
from ..core.geometry import line_offsets, norm, obstacle_violation, sample_positions
from ..core.supervisor import LITERAL_SUPERVISOR, ObstacleLevels

__all__ = ["RigidFormationConfig", "RigidFormationScenario",
           "LITERAL_OBSTACLE_RULE"]

#: constructor kwargs that replace the mission's obstacle supervisor by the thesis' literal rule
#: (the thesis gain lambda_o stays: 0.5, or 1 in "dynamic_obstacle")
LITERAL_OBSTACLE_RULE = dict(LITERAL_SUPERVISOR)


@dataclass(frozen=True)
class RigidFormationConfig(GroundConfig):
    """Mission 2 parameters (thesis defaults; m, rad, s)."""

    VARIANTS = ("open", "static_obstacles", "dynamic_obstacle", "hard", "drift")
    ARENA_LENGTHS = ('spacing',)
    RULES = dict(barycenter=point(), line_angle=real(), spacing=positive(),
                 switch_time=optional(real(0.0)), safe_distance=positive(),
                 ball_safe_distance=positive(), gain_obstacle=positive(),
                 gain_barycenter=positive(), gain_formation=positive(), start_box=box(),
                 segments=segments(), ball_start=point(), ball_velocity=point(),
                 ball_push_time=rule("(start s, end s) with 0 <= start <= end, finite",
                                     lambda v: pair(real(0.0))(v) is None and v[0] <= v[1]),
                 success_barycenter=positive(), success_formation=positive())
    n_robots: int = 5
    duration: float = 100.0
    barycenter: tuple = (0.60, 0.70)  # m
    line_angle: float = float(np.deg2rad(-25.0))  # rad
    spacing: float = 0.30  # m
    switch_time: float | None = 50.0  # s, places inverted; None: never
    safe_distance: float = 0.16  # m, from robots and obstacles
    ball_safe_distance: float = 0.35  # m, from the ball ("dynamic_obstacle")
    gain_obstacle: float = 0.5
    obstacle_levels: int = 2
    braking: bool = True
    activation_range: float | None = 0.30  # m, robot-robot rows become active (braking) below
    obstacle_activation_range: float | None = 0.20  # m, segment rows; the ball's: its d
    gain_barycenter: float = 1.0
    gain_formation: float = 1.0
    start_box: tuple = (1.1, 1.2, 2.0, 2.0)  # m, random start ("open", "static_obstacles")
    segments: tuple = ()  # ((a, b), ...) m segment obstacles
    ball_start: tuple = (-0.05, 1.30)  # m ("dynamic_obstacle")
    ball_velocity: tuple = (0.15, -0.07)  # m/s, scripted push
    ball_push_time: tuple = (3.0, 15.0)  # s, start and end of the push
    success_barycenter: float = 0.03  # m
    success_formation: float = 0.05  # m


_SEGMENTS_B = (((0.70, 1.15), (1.15, 1.15)), ((1.45, 0.55), (1.45, 1.00)))


class RigidFormationScenario(Scenario):
    """Mission 2 hooks on a batch of B environments (see the module docstring).

    Every env runs on its own clock: its line is inverted once its own time reaches
    ``switch_time``, and its ball (``"dynamic_obstacle"``) is pushed while its own time is in
    ``ball_push_time``.
    """

    name = "rigid_formation"
    config_cls = RigidFormationConfig
    variant_defaults = {
        "open": {},
        "hard": {},
        "drift": {"drift_speed": 0.05},
        "static_obstacles": {"segments": _SEGMENTS_B},
        "dynamic_obstacle": {"n_robots": 6, "duration": 40.0, "barycenter": (0.75, 0.90),
                             "line_angle": float(np.deg2rad(65.0)), "safe_distance": 0.20,
                             "gain_obstacle": 1.0, "gain_formation": 2.0, "switch_time": None,
                             "obstacle_activation_range": None},
    }
    n_features = 4
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("barycenter_error", 2), ("formation_error", 2))
    reward_weights = {"obstacle": 1.0, "barycenter": 1.0, "formation": 0.5}
    error_scales = {"obstacle": 0.05, "barycenter": 0.1, "formation": 0.3}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        self.dynamic = dyn = cfg.variant == "dynamic_obstacle"
        self.levels = ObstacleLevels(cfg, segments=cfg.segments,
                                     safe_distance=cfg.ball_safe_distance if dyn else None)
        self.barycenter = Barycenter(gain=cfg.gain_barycenter)
        self.formation = RigidFormation(gain=cfg.gain_formation)
        self.sigma_b = np.asarray(cfg.barycenter, float)
        self.line = line_offsets(cfg.n_robots, cfg.spacing, cfg.line_angle)
        self._ball_v = np.asarray(cfg.ball_velocity, float)

    def layout(self):
        """The arena, the segments (radius 0.005 m) and the ball (radius 0.033 m) if any."""
        seg = np.asarray(self.cfg.segments, float).reshape(-1, 2, 2)
        return Layout(self.arena(), segments=seg, segment_radius=0.005,
                      ball=0.033 if self.dynamic else None)

    def initial_state(self, rng):
        """One env's start, drawn from ``rng`` (the single env's draws, in their order).

        Positions, then headings; the dynamic variant draws nothing and starts its ball at
        ``ball_start``.
        """
        cfg = self.cfg
        if self.dynamic:
            p = self.sigma_b + self.line
            return (p, np.full(cfg.n_robots, cfg.line_angle + np.pi / 2),
                    np.asarray(cfg.ball_start, float))
        p = sample_positions(rng, cfg.n_robots, cfg.start_box, 0.2)
        return p, rng.uniform(-np.pi, np.pi, cfg.n_robots), None

    def ball_script(self, times):
        """Scripted ball velocities (k, B, 2) m/s at the sub-step times ``times`` (B, k).

        The push while ``t0 <= t < t1`` of each env's own clock, NaN elsewhere (the ball rolls
        freely).
        """
        if not self.dynamic:
            return None
        t0, t1 = self.cfg.ball_push_time
        on = ((t0 <= times) & (times < t1)).T  # (k, B)
        return np.where(on[..., None], self._ball_v, np.nan)

    def offsets(self, t: np.ndarray) -> np.ndarray:
        """Desired offsets (B, n, 2) at the envs' times ``t`` (B,).

        Each env's line is inverted once its own time reaches ``switch_time``.
        """
        line = self.line
        st = self.cfg.switch_time
        if st is None:
            return np.broadcast_to(line, (t.shape[0],) + line.shape)
        return np.where((t >= st)[:, None, None], line[::-1], line)

    def stack(self, snap):
        """Obstacle levels, barycenter, formation (offsets (B, 2n) per env)."""
        self.levels.track(snap.ball, snap.ball_velocity)
        B = snap.positions.shape[0]
        return self.levels.rows() + [
            (self.barycenter, self.sigma_b),
            (self.formation, self.offsets(snap.time).reshape(B, -1))]

    def _e(self, snap):
        return self.per_snapshot(snap, self._errors_of)

    def _errors_of(self, snap):
        p, a = snap.positions, snap.alive
        # the mean of the live robots (as p.mean(0) of the single env's live rows)
        cnt = np.maximum(a.sum(axis=1), 1)[:, None]
        mean = np.where(a[..., None], p, 0.0).sum(axis=1) / cnt
        ef = self.offsets(snap.time) - (p - mean[:, None, :])
        return self.sigma_b - mean, np.where(a[..., None], ef, 0.0)

    def errors(self, snap):
        """Obstacle violation, |e_b| and |e_f| (B,) of each env."""
        self.levels.track(snap.ball, snap.ball_velocity)
        eb, ef = self._e(snap)
        return {"obstacle": self.obstacle_violation(snap), "barycenter": batch_norm(eb),
                "formation": batch_norm(ef)}

    def agent_errors(self, snap):
        """``agent_reward``: agent i's formation share ``sqrt(n_alive) |e_f,i|`` (the team error is
        the norm over all robots, so equal shares give the team value)."""
        _, ef = self._e(snap)
        k = np.sqrt(np.maximum(snap.alive.sum(axis=1, keepdims=True), 1))
        return {"formation": k * np.linalg.norm(ef, axis=-1)}

    def feature_bounds(self, box):
        """sigma_b,d - sigma_b with the barycenter in ``box``; the formation error, a slot offset
        (the line's, inverted or not) less ``p_i - sigma_b``, each axis within the box's width."""
        lo, hi = super().feature_bounds(box)
        if box is None:
            return lo, hi
        lo[:2], hi[:2] = offset_bounds(self.sigma_b, self.sigma_b, box)
        w = np.array([box[2] - box[0], box[3] - box[1]])
        lo[2:4], hi[2:4] = self.line.min(axis=0) - w, self.line.max(axis=0) + w
        return lo, hi

    def agent_features(self, snap):
        """(B, n, 4): the shared barycenter error and each agent's formation error."""
        eb, ef = self._e(snap)
        # eb as (B, 1, 2): a (B, 2) block would read as one column per agent when n == 2
        return self.pack_features(snap, eb[:, None, :], ef)

    def success(self, m):
        """(B,) |e_b| < 0.03 m and |e_f| < 0.05 m."""
        return (m.errors["barycenter"] < self.cfg.success_barycenter) & \
            (m.errors["formation"] < self.cfg.success_formation)

    def draw_extras(self, b):
        """The target and the (not inverted) slots, as the single env draws them."""
        return {"target": self.sigma_b, "slots": self.sigma_b + self.line,
                "legend": {"target": "barycenter goal"}}
