r"""Mission 4: escort / entrapment of a target (thesis 4.1.6, 4.4.5, Figs. 4.16-4.20).

Description
    Six robots surround a target (the ball) at the vertices of a regular polygon, with no slot
    assigned in advance (order by angle around the target), guaranteeing an escape window
    l = 0.40 m. The circle radius follows the number of robots in the arena,
    r = l / (2 sin(pi / n)) (4.22): 0.40 m for n = 6, 0.34 m for n = 5.

Tasks, highest priority first
    1. :class:`~nsb_gym.controllers.ObstacleAvoidance`: robots and the target, safe distance 0.20 m;
    2. :class:`~nsb_gym.controllers.Barycenter` = target position, with the target velocity as
       feed-forward;
    3. :class:`~nsb_gym.controllers.Circle` around the target, sigma_d = r^2 / 2;
    4. :class:`~nsb_gym.controllers.Perimeter` around the target, sigma_d = n l (4.23; true
       perimeter, see the erratum in its docstring); or, with ``window_task="sides"``,
       :class:`~nsb_gym.controllers.Sides`: every side at l (gain ``gain_sides``). The perimeter is
       extremal at the regular polygon (its gradient vanishes there), so the sides settle slowly
       (second order); the sides task drives each side to l directly
       (``benchmarks/escort_window.py`` compares them).

Variants
    ``"thesis"`` (default): at t = 13 s robot ``lost_robot`` is taken out of the arena (a failure),
    at t = 17 s it is put back 0.8 m from the target, and at t = 23 s and 28 s the target is pushed
    (0.20 m/s and 0.18 m/s, then it rolls to rest). ``"static"``: no events.
    ``"hard"``: "thesis" with the realism options of :data:`REALISM_HARD`.
    A lost robot keeps its agent (``alive`` = 0, actions ignored) unless ``remove_failed=True``:
    then its agent terminates at the loss and the robot that comes back is a new agent,
    ``robot_<i>_r1`` (PettingZoo never revives a terminated agent).

Agent features (entries 7-12): barycenter error (2, m), the agent's circle error r - |p_i - c|
(1, m), the perimeter error n l - sigma_p (1, m), and the agent's two polygon sides minus l (2, m):
to the previous and to the next robot in angle order around the target.

Reward: ``-(|e_b| / 0.1 + 0.5 max_i |e_c,i| / 0.1 + 0.25 |e_p| / 0.4 + 0.25 e_s / 0.05)
- contact_penalty * contacts`` with ``e_s`` the largest side-length error (m), the quantity the
success test reads (the perimeter task alone fixes only the total length).
Success: every robot within 0.03 m of the radius and every side within 0.05 m of l.
``target_position`` (2,) m is exposed on the unwrapped env.
Version history: v0, initial release (the perimeter task); v1 (issue 17), the escape window
kept by the sides task; v2 (issue 24), v1 with solid contacts and the stall supervisor (each
id's kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import Barycenter, Circle, Perimeter, Sides
from ..core.scenario import Layout, Scenario, batch_norm
from ..core.config import GroundConfig
from ..core.fields import box, choice, integer, optional, point, positive, real, timed
from ..core.geometry import norm, obstacle_violation, roll_rows, sample_positions
from ..core.supervisor import ObstacleLevels

__all__ = ["EscortConfig", "EscortScenario", "escort_radius", "return_position"]


def return_position(cfg, q) -> np.ndarray:
    """Where the lost robot comes back: ``q`` (2,) m (``return_distance`` from the target at
    angle 0.3 rad), moved inside the arena's walls if the target has rolled near one."""
    x0, y0, x1, y1 = cfg.arena
    m = cfg.robot_radius + 0.02  # the walls' faces are 1 cm inside the arena, and 1 cm of play
    return np.clip(q, (x0 + m, y0 + m), (x1 - m, y1 - m))


def escort_radius(window: float, n: int) -> float:
    """Circle radius r = l / (2 sin(pi / n)) (4.22) for escape window ``l`` m and ``n`` robots."""
    return float(window / (2.0 * np.sin(np.pi / n)))


#: the level-4 tasks that keep the escape window (``EscortConfig.window_task``)
WINDOW_TASKS = ("perimeter", "sides")


@dataclass(frozen=True)
class EscortConfig(GroundConfig):
    """Mission 4 parameters (thesis defaults; m, s)."""

    VARIANTS = ("thesis", "static", "hard")
    ARENA_LENGTHS = ('window',)
    RULES = dict(window=positive(), safe_distance=positive(), target_start=point(),
                 gain_obstacle=positive(), gain_barycenter=positive(), gain_circle=positive(),
                 gain_perimeter=positive(), lost_robot=integer(0),
                 loss_time=optional(real(0.0)), return_time=optional(real(0.0)),
                 return_distance=positive(), pushes=timed(point(), increasing=False),
                 start_box=box(), success_radius=positive(), success_side=positive(),
                 window_task=choice(*WINDOW_TASKS), gain_sides=positive())
    n_robots: int = 6
    duration: float = 40.0
    window: float = 0.40  # m, escape window l
    safe_distance: float = 0.20  # m
    target_start: tuple = (1.10, 1.10)  # m
    gain_obstacle: float = 1.0
    gain_barycenter: float = 1.0
    gain_circle: float = 1.0
    gain_perimeter: float = 5.0  # not printed in the thesis; 1 converges too slowly (true perimeter)
    lost_robot: int = 0
    loss_time: float | None = 13.0  # s
    return_time: float | None = 17.0  # s
    return_distance: float = 0.8  # m from the target
    pushes: tuple = ((23.0, (0.20, 0.0)), (28.0, (-0.06, 0.17)))  # (time s, velocity m/s)
    start_box: tuple = (0.3, 0.3, 1.9, 1.9)  # m
    success_radius: float = 0.03  # m
    success_side: float = 0.05  # m
    #: level 4: "perimeter" (4.20-4.23, the thesis) or "sides" (every side at l, :class:`Sides`)
    window_task: str = "perimeter"
    gain_sides: float = 1.0  # the sides task's gain (window_task="sides")


def _polygon(p, c):
    """Order of the robots by angle around ``c`` and, in that order, each robot's side to the
    previous one (n,) m."""
    order = np.argsort(np.arctan2(*(p - c).T[::-1]))
    q = p[order]
    return order, np.hypot(*(q - roll_rows(q, 1)).T)


class EscortScenario(Scenario):
    """Mission 4 hooks on a batch of B environments (see the module docstring).

    Each environment runs the schedule of :class:`EscortScenario` on its own clock: the event
    flags ``done`` (B, E) (loss, return, then one per push) are cleared by :meth:`reset`. The
    circle and perimeter references follow the robots in the arena of each env (``n_active``),
    the tasks hold each env's ball (the target) as their centre.
    """

    name = "escort"
    config_cls = EscortConfig
    variant_defaults = {"thesis": {}, "hard": {},
                        "static": {"loss_time": None, "return_time": None, "pushes": ()}}
    n_features = 6
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (
        ("barycenter_error", 2), ("circle_error", 1), ("perimeter_error", 1), ("sides_error", 2))
    has_target = True
    reward_weights = {"obstacle": 1.0, "barycenter": 1.0, "circle": 0.5, "perimeter": 0.25,
                      "sides": 0.25}
    error_scales = {"obstacle": 0.05, "barycenter": 0.1, "circle": 0.1, "perimeter": 0.4,
                    "sides": 0.05}

    #: columns of ``done``: the loss, the return, then push k at column 2 + k
    LOSS, RETURN = 0, 1

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        if not 0 <= cfg.lost_robot < cfg.n_robots:
            raise ValueError(f"lost_robot: expected an index in [0, {cfg.n_robots}), "
                             f"got {cfg.lost_robot}")
        self.levels = ObstacleLevels(cfg)  # the target (the ball) and the other robots
        self.barycenter = Barycenter(gain=cfg.gain_barycenter)
        self.circle = Circle(cfg.target_start, gain=cfg.gain_circle)
        self.perimeter = Perimeter(cfg.target_start, gain=cfg.gain_perimeter)
        # level 4 with window_task="sides" (the perimeter still gives the perimeter error)
        self.sides = Sides(cfg.target_start, gain=cfg.gain_sides) \
            if cfg.window_task == "sides" else None
        self.done = np.zeros((self.n_envs, 2 + len(cfg.pushes)), dtype=bool)
        n, window = cfg.n_robots, cfg.window
        # references by robots in the arena k = 0..n, the single env's floats
        self._radius = np.array([escort_radius(window, max(k, 2)) for k in range(n + 1)])
        self._sigma_c = np.array([Circle.sigma_d_for_radius(r, 1)[0] for r in self._radius])
        self._sigma_p = np.array([Perimeter.sigma_d_for_window(window, k)[0] for k in range(n + 1)])
        self._return_offset = cfg.return_distance * np.array([np.cos(0.3), np.sin(0.3)])
        self._ball_seen = None  # the target positions (B, 2) the tasks hold
        self._count_seen = None  # and the robots in the arena of that snapshot (B,)

    # world --------------------------------------------------------------------------------
    def layout(self):
        """The arena and the ball (the target, a tennis ball of radius 0.033 m)."""
        return Layout(self.arena(), ball=0.033)

    def initial_state(self, rng):
        """One env's start: the single env's draws, in their order.

        The ball starts at ``target_start``.
        """
        cfg = self.cfg
        p = sample_positions(rng, cfg.n_robots, cfg.start_box, 0.25, avoid=[cfg.target_start],
                             avoid_dist=0.3)
        return p, rng.uniform(-np.pi, np.pi, cfg.n_robots), np.asarray(cfg.target_start, float)

    def reset(self, envs):
        """Clear the event flags of the environments ``envs`` (B,) bool."""
        self.done[envs] = False

    def events(self, sim, envs):
        """The mission schedule in the environments ``envs``.

        Each env runs it by its own clock: loss, return at ``return_distance`` from that env's
        ball, pushes; then a new snapshot of the envs whose robots changed.
        """
        cfg, t, done = self.cfg, sim.time, self.done
        envs = np.asarray(envs, dtype=bool)
        changed = np.zeros(self.n_envs, dtype=bool)
        if cfg.loss_time is not None:
            due = envs & (t >= cfg.loss_time) & ~done[:, self.LOSS]
            for b in np.flatnonzero(due):
                sim.remove_robot(b, cfg.lost_robot)
            done[due, self.LOSS] = True
            changed |= due
        if cfg.return_time is not None:
            due = envs & (t >= cfg.return_time) & ~done[:, self.RETURN]
            if due.any():
                c = sim.ball_position
                for b in np.flatnonzero(due):
                    sim.restore_robot(b, cfg.lost_robot,
                                      return_position(cfg, c[b] + self._return_offset), np.pi + 0.3)
            done[due, self.RETURN] = True
            changed |= due
        for k, (tp, vel) in enumerate(cfg.pushes):
            due = envs & (t >= tp) & ~done[:, 2 + k]
            for b in np.flatnonzero(due):
                sim.push_ball(b, vel)
            done[due, 2 + k] = True
        if changed.any():  # a new snapshot (and noise) in the envs whose robots changed
            sim.refresh(changed)

    def returns(self):
        """The lost robot comes back once (if the variant has a loss and a return)."""
        cfg = self.cfg
        return {cfg.lost_robot: 1} if cfg.loss_time is not None and cfg.return_time is not None \
            else {}

    # tasks --------------------------------------------------------------------------------
    def radius(self, n_active) -> np.ndarray:
        """Desired circle radius (B,) m for ``n_active`` (B,) robots in the arena (4.22)."""
        return self._radius[n_active]

    def _update(self, snap):
        c = snap.ball
        if c is not self._ball_seen:
            self.circle.center = c
            self.perimeter.target = c
            if self.sides is not None:
                self.sides.target = c
            self.levels.track(c, snap.ball_velocity)
            self._ball_seen = c
            self._count_seen = np.count_nonzero(snap.alive, axis=1)
        return c

    def stack(self, snap):
        """The NSB stack of the batch.

        Obstacle levels, barycenter at the target (its velocity fed forward), circle and
        perimeter around it, with each env's references for its robots in the arena.
        """
        c = self._update(snap)
        k = np.count_nonzero(snap.alive, axis=1)
        n = snap.alive.shape[1]
        circle = np.repeat(self._sigma_c[k][:, None], n, axis=1)  # (B, n) row slots
        perimeter = self._sigma_p[k][:, None]  # (B, 1)
        window = (self.perimeter, perimeter) if self.sides is None else \
            (self.sides, self.cfg.window)
        return self.levels.rows() + [(self.barycenter, c, snap.ball_velocity),
                                     (self.circle, circle), window]

    def target(self, snap):
        """The escorted target: each env's ball (B, 2) m."""
        return snap.ball

    # errors and features ------------------------------------------------------------------
    def _e(self, snap):
        return self.per_snapshot(snap, self._errors_of)

    def _errors_of(self, snap):
        c = self._update(snap)
        p, a = snap.positions, snap.alive
        k = np.count_nonzero(a, axis=1)
        d = p - c[:, None, :]
        ec = self._radius[k][:, None] - np.hypot(d[..., 0], d[..., 1])  # (B, n), dead rows unused
        ep = self._sigma_p[k] - self.perimeter.value(p, alive=a)[:, 0]
        return c - self.barycenter.value(p, alive=a), ec, ep

    def _sides(self, snap):
        """:func:`_polygon` of each env around its target (once per snapshot)."""
        return self.per_snapshot(snap, self._sides_of)

    def _sides_of(self, snap):
        """The batched :func:`_polygon`: robots by angle around each env's target.

        Returns the order (B, n) (the alive robots first), in that order each robot's side to
        the previous one (B, n) m (0 past the alive ones), which entries are corners (B, n) and
        the corner count (B, 1) (at least 1).
        """
        p, a, c = snap.positions, snap.alive, snap.ball
        d = p - c[:, None, :]
        ang = np.where(a, np.arctan2(d[..., 1], d[..., 0]), np.inf)
        order = np.argsort(ang, axis=1, kind="stable")
        q = np.take_along_axis(p, order[..., None], axis=1)
        k = np.maximum(np.count_nonzero(a, axis=1), 1)[:, None]
        j = np.arange(p.shape[1])
        prev = np.take_along_axis(q, ((j - 1) % k)[..., None], axis=1)
        side = np.hypot(q[..., 0] - prev[..., 0], q[..., 1] - prev[..., 1])
        corner = j < np.count_nonzero(a, axis=1)[:, None]
        return order, np.where(corner, side, 0.0), corner, k

    def errors(self, snap):
        """The task errors, (B,) each, over the alive robots."""
        eb, ec, ep = self._e(snap)
        _, side, corner, _ = self._sides(snap)
        a, sides = snap.alive, np.abs(side - self.cfg.window)
        return {"obstacle": self.obstacle_violation(snap), "barycenter": batch_norm(eb),
                "circle": np.where(a, np.abs(ec), 0.0).max(axis=1),
                "perimeter": np.abs(ep), "sides": np.where(corner, sides, 0.0).max(axis=1)}

    def agent_features(self, snap):
        """(B, n, 6): barycenter error, own circle error, perimeter error, own two sides - l."""
        eb, ec, ep = self._e(snap)
        order, prev, _, k = self._sides(snap)
        B, n = snap.alive.shape
        window = self.cfg.window
        j = np.arange(n)
        nxt = np.take_along_axis(prev, (j + 1) % k, axis=1)
        out = np.empty((B, n, 6))
        out[..., 0:2] = eb[:, None, :]
        out[..., 2] = ec
        out[..., 3] = ep[:, None]
        np.put_along_axis(out[..., 4], order, prev - window, axis=1)
        np.put_along_axis(out[..., 5], order, nxt - window, axis=1)
        # one (B, n, 6) block: pack_features would read a (B, 2) block as per agent if n == 2
        return self.pack_features(snap, out)

    def success(self, m):
        """Every robot within ``success_radius`` of the radius, every side ``success_side``."""
        return (m.errors["circle"] < self.cfg.success_radius) & \
            (m.errors["sides"] < self.cfg.success_side)

    def draw_extras(self, b):
        """Env ``b``'s target and circle (radius for its robots in the arena)."""
        if self._ball_seen is None:
            return {}
        c = self._ball_seen[b]
        return {"target": c, "circle": (c, float(self._radius[self._count_seen[b]])),
                "legend": {"ball": "escorted target", "target": "its measured position",
                           "circle": "escort circle"}}
