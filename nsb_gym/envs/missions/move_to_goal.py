r"""Move to goal past an obstacle, one Khepera II: NSB against its two baselines (thesis 3.4.2).

Description
    One unicycle robot drives from near the origin to the goal [0.40, -0.03] m past a point
    obstacle at [0.20, -0.05] m (Figs. 3.9-3.13). The mission exists to compare the three ways
    of composing the same two tasks, ``expert_action(method=...)``: ``"nsb"`` (3.7), the robot
    slides along the safety circle; ``"layered"`` (3.1.1, competitive), a saw-tooth on the circle
    as the robot switches between the tasks; ``"motor_schema"`` (3.1.2, cooperative, weights
    1 and 1), a smooth path that enters the circle.

Tasks, highest priority first (3.4.2)
    1. obstacle avoidance, :math:`\sigma_1 = |p - p_o|`, :math:`\sigma_{1,d} = d = 0.08` m,
       :math:`J_1 = r^T`, :math:`v_1 = J_1^\dagger \lambda_1 (d - |p - p_o|)`, :math:`N_1 = I -
       r r^T`, :math:`\lambda_1 = 10` (:class:`~nsb_gym.controllers.ObstacleAvoidance`). The
       supervisor activates it only when the obstacle is closer than 0.10 m
       (``obstacle_activation_range``) *and* lies in the advancing direction, taken as the
       direction of the move-to-goal velocity
       (:func:`~nsb_gym.controllers.in_advancing_direction`; ours, see there). Between 0.08 m and
       0.10 m the active task pulls the robot in to d, as (4.25) does.
    2. move to goal, :math:`\sigma_2 = p`, :math:`J_2 = I`, :math:`v_2 = \Lambda_2 (p_g - p)`,
       :math:`\Lambda_2 = I` (:class:`~nsb_gym.controllers.MoveToGoal`).

    The composed velocity is saturated at 5 cm/s, and the point-offset heading controller
    (:mod:`nsb_gym.controllers.unicycle`) at 130 deg/s; 50 ms sampling (the tethered
    experiment of 3.4.2).

Variants
    ``"thesis"`` (default): the ideal robot. ``"hard"``: the Khepera's wheel-speed quantization
    (0.8 cm/s, 9 deg/s, experienced in the experiments of 3.4.2) and 5 mm / 1 deg measurement
    noise, on the tethered link (every command arrives within its 50 ms).

Start
    The thesis prints no start; ours is [0, 0] m heading along +x (the start of Figs.
    3.11-3.13), moved per seed uniformly within ``start_spread`` m on each axis and
    ``start_heading_spread`` rad. The straight line to the goal passes 0.02-0.045 m from the
    obstacle, so every start meets the safety circle.

Measured (seeds 0-9; ``tests/test_chapter3.py``, ``nsb-gym compare move_to_goal``): the
smallest robot-obstacle distance is 7.88-7.95 cm with NSB (it slides on the circle within 3 mm),
5.85-6.09 cm with motor schema (it enters the circle) and 7.67-7.68 cm with layered, which
switches 48-72 times on the circle (the saw-tooth). All three reach the goal: NSB in 9.6-10.0 s,
motor schema in 9.6-9.9 s, layered in 21.9-26.8 s (the unicycle turns back and forth at each
switch). In ``"hard"`` NSB and motor schema still reach it (7.68-8.07 cm and 5.73-6.20 cm);
layered, whose small radial commands the quantization rounds away, stays on the circle.

Info (per env): ``obstacle_active`` whether task 1 is active (closer than 0.10 m and ahead),
``active_task`` the task the layered rule runs now (0 none, 1 obstacle avoidance, 2 move to
goal: the highest active task with an error above the layered tolerance of
:func:`~nsb_gym.controllers.layered`), ``switches`` how many times that task has changed between
1 and 2 this episode (the layered scheme's switches when the layered expert drives; for the
others a diagnostic), ``obstacle_distance`` |p - p_o| m now and ``min_obstacle_distance`` over
the episode, ``goal_time`` s when the robot first came within ``goal_tolerance`` of the goal
(-1 before).

Agent features (entries 7-10): the goal and the obstacle relative to the robot (m).
Task errors: ``obstacle`` the intrusion max(0, d - |p - p_o|) m, ``goal`` |p_g - p| m.
Reward: ``-(e_o / 0.01 + e_g / 0.1) - contact_penalty * new contacts``.
Success: |p_g - p| < ``goal_tolerance`` (5 mm). The episode truncates after ``duration`` (40 s).
Version history: v0, initial release; v1 (issue 24), solid contacts (each id's kwargs: the
mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np

from ...controllers import MoveToGoal, ObstacleAvoidance, in_advancing_direction, layered
from ..core.scenario import Layout, Scenario, offset_bounds
from ..core.config import GroundConfig
from ..core.fields import point, positive, real

__all__ = ["MoveToGoalConfig", "MoveToGoalScenario", "FAR", "LAYERED_TOLERANCE",
           "check_single_robot", "MOVE_TO_GOAL_HARD"]

#: where a mission puts an obstacle its robot does not perceive (out of every range), m
FAR = 1.0e3
#: the layered baseline's tolerance (the default of :func:`~nsb_gym.controllers.layered`), m
LAYERED_TOLERANCE = float(inspect.signature(layered).parameters["tolerance"].default)

#: info codes of the task the layered rule runs
NO_TASK, OBSTACLE_TASK, GOAL_TASK = 0, 1, 2


def check_single_robot(cfg) -> None:
    """The checks the chapter-3 configs share: one robot, one obstacle level, no braking."""
    if cfg.n_robots != 1:
        raise ValueError(f"n_robots: the chapter-3 missions have one robot; got {cfg.n_robots}")
    if cfg.obstacle_levels != 1 or cfg.braking:
        raise ValueError("obstacle_levels/braking: the chapter-3 missions have one obstacle and "
                         "the thesis' rule (obstacle_levels=1, braking=False)")


#: the "hard" variant: the Khepera's encoder quantization and the vision noise of the
#: ground missions (:data:`~nsb_gym.envs.core.config.REALISM_HARD`), but the tethered link of
#: 3.4.2: every 50 ms command arrives, on time
MOVE_TO_GOAL_HARD = dict(command_period=None, packet_loss=0.0, command_delay=0)


@dataclass(frozen=True)
class MoveToGoalConfig(GroundConfig):
    """Move-to-goal parameters (thesis 3.4.2; m, s, rad)."""

    VARIANTS = ("thesis", "hard")
    RULES = dict(goal=point(), obstacle=point(), obstacle_radius=positive(),
                 safe_distance=positive(), gain_obstacle=positive(), gain_goal=positive(),
                 start=point(), start_spread=real(0.0), start_heading_spread=real(0.0),
                 goal_tolerance=positive())
    min_robots = 1
    n_robots: int = 1
    duration: float = 40.0  # s (the layered scheme needs about 26 s)
    dt: float = 0.05  # s, the 50 ms sampling of 3.4.2
    n_substeps: int = 5
    arena: tuple = (-0.10, -0.20, 0.55, 0.15)
    max_speed: float = 0.05  # m/s, 5 cm/s
    max_turn_rate: float = float(np.deg2rad(130.0))  # rad/s
    n_neighbours: int = 0  # no other robot
    n_obstacles: int = 1
    obstacle_activation_range: float | None = 0.10  # m, the obstacle is recognized within
    goal: tuple = (0.40, -0.03)  # m
    obstacle: tuple = (0.20, -0.05)  # m
    obstacle_radius: float = 0.01  # m, a thin post (ours)
    safe_distance: float = 0.08  # m, d
    gain_obstacle: float = 10.0  # lambda_1
    gain_goal: float = 1.0  # Lambda_2 = gain I
    start: tuple = (0.0, 0.0)  # m (ours)
    start_spread: float = 0.01  # m, uniform per axis
    start_heading_spread: float = float(np.deg2rad(10.0))  # rad, uniform
    goal_tolerance: float = 0.005  # m

    def __post_init__(self):
        super().__post_init__()
        check_single_robot(self)
        r = self.obstacle_activation_range
        if r is not None and r < self.safe_distance:
            raise ValueError(f"obstacle_activation_range: must be >= safe_distance "
                             f"({self.safe_distance} m), got {r}")


class MoveToGoalScenario(Scenario):
    """Move-to-goal hooks on a batch of B environments (see the module docstring)."""

    name = "move_to_goal"
    config_cls = MoveToGoalConfig
    variant_defaults = {"thesis": {}, "hard": MOVE_TO_GOAL_HARD}
    n_features = 4
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("to_goal", 2), ("to_obstacle", 2))
    reward_weights = {"obstacle": 1.0, "goal": 1.0}
    error_scales = {"obstacle": 0.01, "goal": 0.1}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        self.goal = np.asarray(cfg.goal, float)
        #: the one robot's desired position (the demo's barycenter target: one robot is its own
        #: barycenter)
        self.sigma_b = self.goal
        self.point = np.asarray(cfg.obstacle, float)
        self.obstacle = ObstacleAvoidance(self.point[None], safe_distance=cfg.safe_distance,
                                          activation_range=cfg.obstacle_activation_range,
                                          avoid_robots=False, gain=cfg.gain_obstacle)
        self.move = MoveToGoal(gain=cfg.gain_goal)
        B = self.n_envs
        self.active_task = np.zeros(B, dtype=np.int64)
        self.switches = np.zeros(B, dtype=np.int64)
        self.obstacle_active = np.zeros(B, dtype=bool)
        self.min_distance = np.full(B, np.inf)
        self.goal_time = np.full(B, -1.0)
        self._last = np.zeros(B, dtype=np.int64)

    # hooks --------------------------------------------------------------------------------
    def layout(self):
        """The arena and the obstacle (a post of radius ``obstacle_radius``)."""
        return Layout(self.arena(), points=self.point[None], point_radius=self.cfg.obstacle_radius)

    def initial_state(self, rng):
        """``start`` moved within ``start_spread`` m per axis, heading 0 within the spread.

        The heading is uniform within ``start_heading_spread`` rad (the position, then the
        heading, from ``rng``).
        """
        cfg = self.cfg
        p = np.asarray(cfg.start, float) + rng.uniform(-1.0, 1.0, 2) * cfg.start_spread
        h = rng.uniform(-1.0, 1.0) * cfg.start_heading_spread
        return p[None], np.array([h]), None

    def reset(self, envs):
        """No switch yet; the distances of a new episode."""
        self.switches[envs] = 0
        self._last[envs] = NO_TASK
        self.min_distance[envs] = np.inf
        self.goal_time[envs] = -1.0

    def _perceived(self, p):
        """(B, 1, 2) the obstacle as the robot perceives it, and (B,) whether it is ahead.

        Where it is when it lies in the advancing direction, else :data:`FAR` (no row).
        """
        ahead = in_advancing_direction(p, self.point, self.goal - p)
        return np.where(ahead[:, None], self.point, FAR)[:, None, :], ahead

    def stack(self, snap):
        """Obstacle avoidance (the perceived obstacle), move to goal."""
        p = snap.positions[:, 0]
        pts, _ = self._perceived(p)
        self.obstacle.set_obstacles(points=pts)
        return [(self.obstacle, None),
                (self.move, np.broadcast_to(self.goal, (p.shape[0], 2)))]

    def _layered_task(self, snap):
        """(B,) the task the layered rule runs at ``snap`` and whether task 1 is active."""
        p = snap.positions[:, 0]
        pts, ahead = self._perceived(p)
        dist = np.hypot(*(p - self.point).T)
        active = ahead & (dist < self.obstacle.activation_range)
        e1 = np.abs(self.cfg.safe_distance - dist)
        e2 = np.hypot(*(self.goal - p).T)
        task = np.where(active & (e1 > LAYERED_TOLERANCE), OBSTACLE_TASK,
                        np.where(e2 > LAYERED_TOLERANCE, GOAL_TASK, NO_TASK))
        return task, active

    def events(self, sim, envs):
        """The layered selection and its switches, the distances and the goal time.

        The selection from the measured snapshot, the distances from the true state.
        """
        task, active = self._layered_task(sim.snap)
        fresh = envs & (sim.steps == 0)
        change = envs & ~fresh & (task != self._last) & (task != NO_TASK) & (self._last != NO_TASK)
        self.switches += change
        self._last = np.where(envs, task, self._last)
        self.active_task = np.where(envs, task, self.active_task)
        self.obstacle_active = np.where(envs, active, self.obstacle_active)
        p = sim.true_snap.positions[:, 0]
        d = np.hypot(*(p - self.point).T)
        self.min_distance = np.where(envs, np.minimum(self.min_distance, d), self.min_distance)
        at = envs & (self.goal_time < 0) & (np.hypot(*(p - self.goal).T) < self.cfg.goal_tolerance)
        self.goal_time = np.where(at, sim.time, self.goal_time)

    def errors(self, snap):
        """The intrusion into the safe distance and the distance to the goal (B,) m."""
        p = snap.positions[:, 0]
        d = np.hypot(*(p - self.point).T)
        return {"obstacle": np.maximum(0.0, self.cfg.safe_distance - d),
                "goal": np.hypot(*(self.goal - p).T)}

    def feature_bounds(self, box):
        """The goal and the obstacle less a position in ``box``."""
        lo, hi = super().feature_bounds(box)
        if box is None:
            return lo, hi
        lo[:2], hi[:2] = offset_bounds(self.goal, self.goal, box)
        lo[2:4], hi[2:4] = offset_bounds(self.point, self.point, box)
        return lo, hi

    def agent_features(self, snap):
        """(B, 1, 4): the goal and the obstacle relative to the robot."""
        p = snap.positions[:, 0]
        return self.pack_features(snap, self.goal - p, self.point - p)

    def success(self, m):
        """(B,) the robot is within ``goal_tolerance`` of the goal."""
        return m.errors["goal"] < self.cfg.goal_tolerance

    @property
    def safety_radius(self):
        """No robot-robot distance (one robot): 0, nothing drawn around the robot."""
        return 0.0

    def info(self, sim):
        """The mission's info entries (see the module docstring).

        ``obstacle_active``, ``active_task``, ``switches``, ``obstacle_distance``,
        ``min_obstacle_distance``, ``goal_time``.
        """
        p = sim.true_snap.positions[:, 0]
        return {"obstacle_active": self.obstacle_active.copy(),
                "active_task": self.active_task.copy(), "switches": self.switches.copy(),
                "obstacle_distance": np.hypot(*(p - self.point).T),
                "min_obstacle_distance": self.min_distance.copy(),
                "goal_time": self.goal_time.copy()}

    def draw_extras(self, b):
        """The goal, the safety circle (d) and the recognition circle (0.10 m); no barycenter."""
        rings = [(self.point, self.cfg.safe_distance)]
        if self.obstacle.activation_range != self.cfg.safe_distance:
            rings.append((self.point, self.obstacle.activation_range))
        return {"target": self.goal, "circles": rings, "barycenter": False,
                "legend": {"target": "goal", "circles": "obstacle safe / activation distance"}}
