r"""Mission 3: switching circular formation with a dynamic obstacle (thesis 4.4.4, Figs. 4.14-4.15).

Description
    Six robots start on a line, reach slots on a circle around the barycenter target, then, each
    time the formation error falls below a threshold, every robot swaps with the diametrically
    opposite slot; three swaps. The ball crosses the circle during the last swap. All robots
    converge on the centre at each swap: the high-traffic test of the thesis.

Tasks, highest priority first (as mission 2)
    1. :class:`~nsb_gym.controllers.ObstacleAvoidance` (robots 0.16 m, ball 0.30 m), lambda_o = 2,
       as ``obstacle_levels`` = 3 levels: each robot's closest obstacle, then its second and
       third closest (thesis 4.1.7: simultaneous obstacles get priorities by distance, closest
       first), with braking rows (robots inside 0.30 m, the ball inside 0.50 m) and the ball's
       measured velocity fed forward;
    2. :class:`~nsb_gym.controllers.Barycenter`, sigma_b,d = [1.10, 1.10] m, Lambda_b = I2;
    3. :class:`~nsb_gym.controllers.RigidFormation`, the slots of a regular polygon, Lambda_f = I.

Obstacle supervisor (our choice; the thesis reports the swaps "avoiding collision among the
robots and with the obstacle" but not how its supervisor got there). With the literal rule (one
closest obstacle per robot, active only inside d, lambda_o = 1: the kwargs
:data:`LITERAL_OBSTACLE_RULE`) six robots converging on the centre touch in 42 of 48 seeds of
the ideal variant (1191 robot-robot contacts in all): the closest obstacle stops a robot only
once inside d, while nothing stops it entering the safety circle of the second closest, and the
pushed ball is faster than a lambda_o = 1 push-out. The defaults gave no contact in 48 seeds
(0-47) and the three swaps in 41 of them within 100 s; the others stall in the symmetric local
minimum of 4.1.7, which the thesis says measurement noise resolves (the "hard" variant: 47 of
48 seeds finish; ``python benchmarks/fidelity.py --mission circular_formation``).

The thesis does not give the radius: we use 0.40 m (a 6-robot circle with 0.40 m between
neighbours, clear of the 0.16 m safety distance, fitting the 2 m arena). Swap threshold: formation
error norm below 0.05 m. A swap rolls the slot assignment by n // 2 (diametrically opposite for
even n). The ball starts outside the circle and is pushed straight through it at 0.15 m/s when
the last swap starts. Duration 100 s.

Variants: ``"switching"`` (default), ``"hard"`` (with the realism options of :data:`REALISM_HARD`),
``"drift"`` (ours, issue 14: "switching" in a current of 0.05 m/s whose direction is drawn per
episode, which the NSB expert does not model; over 16 seeds it costs 2,199 +- 752 of return and
success falls from 81 % to 44 %, ``benchmarks/model_errors.py``).

Agent features (entries 7-11): barycenter error (2, m), own formation error (2, m), and the
number of swaps done (1, count).

Reward: ``-(|e_b| / 0.1 + 0.5 |e_f| / 0.3) + 1 per completed swap - contact_penalty * contacts``;
with ``agent_reward=True`` agent i's own reward has ``sqrt(n) |e_f,i|`` in place of ``|e_f|``.
``reward_weights={"swaps_left": w}`` adds ``-w`` per step and swap still to do. The default (no
weight) rewards stalling: a swap starts when the formation error falls below 0.05 m and costs
about 160 of return in formation error, while the +1 bonus is small, so holding the error just
above the threshold forever pays more than the mission. A PPO residual found exactly that
(issue 14, drift variant, 30 test seeds: -531 return against NSB's -3,215, with 0 swaps in 30 of
30 seeds). With ``w = 1`` the mission pays more than stalling (NSB on the ideal variant: -2,399;
stalling: about -3,430), but PPO still settled on stalling (2.93 of 3 swaps left;
``results/circular_drift_swaps_w1/``); ``train/configs/circular_*`` use ``w = 5``.
Success: the three swaps done and |e_f| < 0.05 m.
Version history: v0, initial release; v1 (issue 24), solid contacts, the stall supervisor and
the walls as obstacles (each id's kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import Barycenter, RigidFormation
from ..core.scenario import Layout, Scenario, batch_norm, offset_bounds
from ..core.config import GroundConfig
from ..core.fields import integer, point, positive, real, rule
from ..core.geometry import line_offsets, norm, obstacle_violation, polygon_offsets
from ..core.supervisor import LITERAL_SUPERVISOR, ObstacleLevels

__all__ = ["CircularFormationConfig", "CircularFormationScenario",
           "LITERAL_OBSTACLE_RULE"]

#: constructor kwargs that replace the mission's obstacle supervisor by the thesis' literal rule
LITERAL_OBSTACLE_RULE = dict(LITERAL_SUPERVISOR, gain_obstacle=1.0)


@dataclass(frozen=True)
class CircularFormationConfig(GroundConfig):
    """Mission 3 parameters (m, s)."""

    VARIANTS = ("switching", "hard", "drift")
    ARENA_LENGTHS = ('radius',)
    RULES = dict(barycenter=point(), radius=positive(), n_swaps=integer(0),
                 swap_threshold=positive(), safe_distance=positive(),
                 ball_safe_distance=positive(), gain_obstacle=positive(),
                 gain_barycenter=positive(), gain_formation=positive(), ball_speed=real(0.0),
                 ball_push_duration=real(0.0),
                 start_line=rule("((x, y) m, spacing m > 0), finite",
                                 lambda v: isinstance(v, (tuple, list)) and len(v) == 2
                                 and point()(v[0]) is None and positive()(v[1]) is None),
                 success_formation=positive())
    n_robots: int = 6
    duration: float = 100.0
    barycenter: tuple = (1.10, 1.10)  # m
    radius: float = 0.40  # m (not given in the thesis)
    n_swaps: int = 3
    swap_threshold: float = 0.05  # m, formation error norm that triggers the next swap
    safe_distance: float = 0.16  # m between robots
    activation_range: float = 0.30  # m, robot rows become active (and start braking) below this
    ball_safe_distance: float = 0.30  # m from the ball
    obstacle_activation_range: float = 0.50  # m, ball rows become active below this
    obstacle_levels: int = 3  # obstacle priority levels per robot: closest, second closest, ...
    braking: bool = True  # rows between d and the activation range hold it while approaching
    ball_feedforward: bool = True  # the ball's measured velocity enters the ball rows (3.6)
    gain_obstacle: float = 2.0
    gain_barycenter: float = 1.0
    gain_formation: float = 1.0
    ball_speed: float = 0.15  # m/s
    ball_push_duration: float = 12.0  # s
    start_line: tuple = ((0.35, 0.35), 0.25)  # first robot (m) and spacing (m), along x
    success_formation: float = 0.05  # m


class CircularFormationScenario(Scenario):
    """Mission 3 hooks on a batch of B environments (see the module docstring).

    Mission state, one entry per env: ``swaps`` (B,) swaps started, ``swap_times`` (B, n_swaps)
    their times (NaN: not yet), ``ball_t0`` (B,) the start of the ball's push (NaN: not started)
    and ``new_swaps`` (B,) the swaps begun at this step (the reward's +1 each, so the reward is
    stateless; 0 after a reset).
    """

    name = "circular_formation"
    config_cls = CircularFormationConfig
    variant_defaults = {"switching": {}, "hard": {}, "drift": {"drift_speed": 0.05}}
    n_features = 5
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("barycenter_error", 2), ("formation_error", 2), ("swaps_done", 1))
    reward_weights = {"obstacle": 1.0, "barycenter": 1.0, "formation": 0.5}
    error_scales = {"obstacle": 0.05, "barycenter": 0.1, "formation": 0.3, "swaps_left": 1.0}

    #: the ball's radius m (the single world's default tennis ball)
    ball_radius = 0.033

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        B, n = self.n_envs, cfg.n_robots
        self.levels = ObstacleLevels(cfg, safe_distance=cfg.ball_safe_distance)
        self.barycenter = Barycenter(gain=cfg.gain_barycenter)
        self.formation = RigidFormation(gain=cfg.gain_formation)
        self.sigma_b = np.asarray(cfg.barycenter, float)
        self.slots = polygon_offsets(n, cfg.radius)
        # the n_swaps + 1 distinct assignments (slot offsets rolled by n // 2 per swap)
        self._rolls = np.stack([np.roll(self.slots, k * (n // 2), axis=0)
                                for k in range(cfg.n_swaps + 1)])
        self._rolls.setflags(write=False)
        self._ball_home = self.sigma_b + np.array([-cfg.radius - 0.45, 0.05])
        self._ball_v = np.array([cfg.ball_speed, 0.0])
        self.swaps = np.zeros(B, dtype=np.int64)
        self.swap_times = np.full((B, cfg.n_swaps), np.nan)
        self.ball_t0 = np.full(B, np.nan)
        self.new_swaps = np.zeros(B, dtype=np.int64)
        self._rewarded = np.zeros(B, dtype=np.int64)  # swaps already counted in new_swaps
        self._assign_key = self._assign = None

    def layout(self):
        """The arena and the ball (no static obstacles)."""
        return Layout(self.arena(), ball=self.ball_radius)

    def initial_state(self, rng):
        """Robots on the start line with normal noise, random headings, the ball at home.

        The single env's draws, in their order.
        """
        cfg = self.cfg
        n = cfg.n_robots
        (x0, y0), step = cfg.start_line
        p = np.array([x0, y0]) + line_offsets(n, step, 0.0) + (n - 1) / 2 * step * np.array([1, 0])
        p = p + rng.normal(0.0, 0.01, p.shape)
        return p, rng.uniform(-np.pi, np.pi, n), self._ball_home.copy()

    def reset(self, envs):
        """No swap, no push, no bonus in the environments ``envs``."""
        self.swaps[envs] = 0
        self.swap_times[envs] = np.nan
        self.ball_t0[envs] = np.nan
        self.new_swaps[envs] = 0
        self._rewarded[envs] = 0

    def assignment(self) -> np.ndarray:
        """Current slot offsets (B, n, 2) of every robot of every env (read-only)."""
        key = self.swaps.tobytes()
        if key != self._assign_key:
            a = self._rolls[self.swaps]
            a.setflags(write=False)
            self._assign_key, self._assign = key, a
        return self._assign

    def events(self, sim, envs):
        """The swap rule of the environments ``envs``.

        A measured formation error norm below ``swap_threshold`` starts the next swap; the last
        one starts the ball's push.
        """
        cfg = self.cfg
        act = envs & (self.swaps < cfg.n_swaps)
        if act.any():
            ef = self._e(sim.snap)[1]
            hit = act & (batch_norm(ef) < cfg.swap_threshold)
            if hit.any():
                idx = np.flatnonzero(hit)
                self.swap_times[idx, self.swaps[idx]] = sim.time[idx]
                self.swaps[idx] += 1
                last = hit & (self.swaps == cfg.n_swaps)
                self.ball_t0[last] = sim.time[last]
        # the swaps begun during this step (the reward's bonus); the reset's own call (step 0)
        # records none, and a swap at reset counts at the first step, as in the single env
        stepped = envs & (sim.steps > 0)
        self.new_swaps[envs & ~stepped] = 0
        self.new_swaps[stepped] = self.swaps[stepped] - self._rewarded[stepped]
        self._rewarded[stepped] = self.swaps[stepped]

    def ball_script(self, times):
        """``ball_speed`` along x during the push, NaN elsewhere; None while no env pushes."""
        t0 = self.ball_t0[:, None]
        on = (t0 <= times) & (times < t0 + self.cfg.ball_push_duration)  # NaN: never
        if not on.any():
            return None
        out = np.full(times.shape[::-1] + (2,), np.nan)
        out[on.T] = self._ball_v
        return out

    def stack(self, snap):
        """Obstacle levels (the ball tracked), barycenter, formation (per-env slots)."""
        self.levels.track(snap.ball, snap.ball_velocity)
        return self.levels.rows() + [
            (self.barycenter, self.sigma_b),
            (self.formation, self.assignment().reshape(self.n_envs, -1))]

    def _e(self, snap):
        return self.per_snapshot(snap, self._errors_of, self.swaps.tobytes())

    def _errors_of(self, snap):
        p, a = snap.positions, snap.alive
        if a.all():
            mean = p.mean(axis=1)
        else:
            w = a[..., None]
            mean = np.where(w, p, 0.0).sum(axis=1) / np.maximum(a.sum(axis=1), 1)[:, None]
        ef = self.assignment() - (p - mean[:, None, :])
        if not a.all():
            ef = np.where(a[..., None], ef, 0.0)
        return self.sigma_b - mean, ef

    def errors(self, snap):
        """Obstacle violation, barycenter and formation error norms, swaps left."""
        self.levels.track(snap.ball, snap.ball_velocity)
        eb, ef = self._e(snap)
        return {"obstacle": self.obstacle_violation(snap), "barycenter": batch_norm(eb),
                "formation": batch_norm(ef),
                "swaps_left": (self.cfg.n_swaps - self.swaps).astype(np.float64)}

    def agent_errors(self, snap):
        """``agent_reward``: agent i's formation share ``sqrt(n_alive) |e_f,i|`` (the team error is
        the norm over all robots, so equal shares give the team value)."""
        _, ef = self._e(snap)
        k = np.sqrt(np.maximum(snap.alive.sum(axis=1, keepdims=True), 1))
        return {"formation": k * np.linalg.norm(ef, axis=-1)}

    def feature_bounds(self, box):
        """sigma_b,d - sigma_b with the barycenter in ``box``; the formation error, a slot of the
        circle less ``p_i - sigma_b``, each axis within the box's width; swaps in [0, n_swaps]
        (bounded whatever the positions)."""
        lo, hi = super().feature_bounds(box)
        lo[4], hi[4] = 0.0, float(self.cfg.n_swaps)
        if box is None:
            return lo, hi
        lo[:2], hi[:2] = offset_bounds(self.sigma_b, self.sigma_b, box)
        w = np.array([box[2] - box[0], box[3] - box[1]])
        lo[2:4], hi[2:4] = self.slots.min(axis=0) - w, self.slots.max(axis=0) + w
        return lo, hi

    def agent_features(self, snap):
        """Barycenter error, own formation error, swaps done."""
        eb, ef = self._e(snap)
        # eb as (B, 1, 2): a (B, 2) block would read as per-agent columns when n == 2
        return self.pack_features(snap, eb[:, None, :], ef, self.swaps.astype(np.float64))

    def reward(self, m):
        """The default shaping plus 1 per swap begun at this step (stateless)."""
        return super().reward(m) + self.new_swaps

    def success(self, m):
        """The three swaps done and the formation held."""
        return (self.swaps >= self.cfg.n_swaps) & \
            (m.errors["formation"] < self.cfg.success_formation)

    def draw_extras(self, b):
        """Target, env ``b``'s current slots and the circle."""
        return {"target": self.sigma_b, "slots": self.sigma_b + self.assignment()[b],
                "circle": (self.sigma_b, self.cfg.radius),
                "legend": {"target": "barycenter goal", "slots": "slot",
                           "circle": "formation circle", "ball": "moving obstacle"}}
