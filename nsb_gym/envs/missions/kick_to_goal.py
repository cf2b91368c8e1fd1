r"""Kick a ball into a goal, one Khepera II with a finite-state supervisor (thesis 3.5).

Description
    One unicycle robot kicks a rubber ball (a Pymunk dynamic body) toward the goal point
    [1.20, 0.40] m, kicks again if the ball stops short, and then goes to its rest position
    [0.80, 0.30] m (Figs. 3.15-3.18). The NSB supervisor is a finite-state system (3.5) whose
    state picks the tasks and their priorities:

    ======================  ==================================  ==========  =========
    state (``fsm_state``)   what the robot does                 primary     secondary
    ======================  ==================================  ==========  =========
    0 prepare kick          goes to the kick point behind the   a           b
                            ball on the ball-goal line
    1 execute kick          drives through the ball along the   c           -
                            ball-goal direction
    2 wait                  stops (holds where it was hit) and  a           b
                            watches the ball
    3 hold rest position    goes to the rest position           a           b
    ======================  ==================================  ==========  =========

    Tasks: a) obstacle avoidance of the ball (3.4.2 a: safe distance 0.08 m, recognized within
    0.10 m and only when it lies in the advancing direction, ``lambda_a = 1``); b) move to goal
    (3.4.2 b, ``Lambda_b = I``) toward the state's point; c) execute kick,
    :math:`v_c = \lambda_{c,1} d_g \mathrm{sign}(\Delta\theta) r_g^\perp + \lambda_{c,2}
    e^{-\Delta\theta^2/\alpha} r_g` (:func:`~nsb_gym.controllers.kick_velocity`) with
    :math:`\lambda_{c,1} = 3`, :math:`\lambda_{c,2} = 30` cm/s = 0.30 m/s (the thesis' gains are
    in its Khepera units, cm), :math:`\alpha = 0.8`. Task c has no null space, so nothing runs
    below it. In a batch every env has its own state: the stack is the same two levels
    everywhere (the ball's avoidance, switched off in execute kick, and one J = I task,
    :class:`~nsb_gym.controllers.ExecuteKick`, carrying b or c). 100 ms sampling; saturation
    23 cm/s and 100 deg/s.

Transitions (ours where 3.5 gives only words; checked every step on the measured snapshot)
    * prepare kick -> execute kick when the robot is within ``kick_tolerance`` (1.5 cm) of the
      kick point, ``kick_distance`` (0.12 m, outside the 0.10 m recognition range) behind the
      ball;
    * execute kick -> wait when the ball moves faster than ``impact_speed`` (5 cm/s): the
      impact; back to prepare kick if no impact came within ``kick_timeout`` (3 s);
    * wait -> prepare kick when the ball has slowed under ``rest_speed`` (3 cm/s) outside the
      goal (a second kick);
    * any state -> hold rest position when the ball is in the goal (its centre within
      ``goal_radius`` = 0.10 m of the goal point: a **goal**, counted in ``goals``) or out of
      the field (its centre within ``out_margin`` = 0.05 m of a wall). Hold rest position is
      final.

Variants: ``"thesis"`` (default), the ideal robot; ``"hard"``, the realism of the ground
missions (:data:`~nsb_gym.envs.core.config.REALISM_HARD`), which is 3.5's setup: vision noise
(0.5 cm, 1 deg), a slower radio link (0.12 s command period, 5 % of the packets lost, one step
of delay) and the wheel-speed quantization.

The ball (ours: the thesis shows a small rubber ball, Fig. 3.14, and prints no numbers):
radius 0.02 m, 30 g, restitution 0.6 against the robot (Pymunk multiplies the shapes'
elasticities: the robots' shape is given elasticity 1 here, the ball's 0.6; the walls' 0, so the
ball stops at a wall), friction 0.5, and it keeps 50 % of its velocity after 1 s of rolling
(``ball_damping``): the expert's kicks (about 0.26 m/s) roll about 0.4 m, so a ball that
starts more than about 0.5 m from the goal needs a second kick, as in Fig. 3.16.

Start (per seed): the robot at the rest position with a heading uniform in [-pi, pi); the ball
uniform in ``ball_box`` ([0.50, 0.95] x [0.15, 0.65] m, 0.25-0.75 m from the goal), at least
``start_gap`` (0.15 m) from the robot. Some balls are in front of the robot, which must go
around them (task a) to reach the kick point.

Measured (``tests/test_chapter3.py``): the expert scores in 50 of 50 seeds (1000-1049; 15 with
one kick, 35 with two, the goal after 4.9-18.7 s), and 20 of 20 in the test (seeds 100-119);
its supervisor runs prepare kick, execute kick, wait (repeated for a second kick), hold rest
position, in this order. In ``"hard"`` it scores in 46 of 50: with the command delay the robot
sometimes bumps the ball out of the field while it goes around it (lambda_a = 1 is slow for
23 cm/s).

Info (per env): ``fsm_state`` (0-3, above), ``goals`` the goals scored this episode (0 or 1:
hold rest position is final), ``kicks`` the impacts, ``ball_position`` (2,) m, ``kick_point``
(2,) m. Agent features (entries 7-16): the ball and the kick point relative to the robot, the
goal relative to the ball (m), the state one-hot (4).
Task errors: ``obstacle`` the intrusion into the ball's safe distance outside execute kick (m),
``ball_goal`` |p_ball - p_goal| m, ``robot_target`` the distance to the state's point (m, 0 in
execute kick). Reward: ``-(e_o / 0.02 + e_bg / 0.5 + 0.1 e_rt / 0.5) + goal_bonus`` per goal;
``contact_penalty`` defaults to 0 (the kicks are contacts).
Success: a goal has been scored. The episode truncates after ``duration`` (40 s).
Version history: v0, initial release; v1 (issue 24), solid contacts (each id's kwargs: the
mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import (
    ExecuteKick,
    ObstacleAvoidance,
    in_advancing_direction,
    kick_target,
    kick_velocity,
)
from ..core.scenario import Scenario, Layout
from ..core.config import GroundConfig
from ..core.fields import box, point, positive, real
from .move_to_goal import FAR, check_single_robot

__all__ = ["KickToGoalConfig", "KickToGoalScenario", "FSM_STATES", "PREPARE", "EXECUTE", "WAIT",
           "REST"]

#: the supervisor's states (``info["fsm_state"]``)
PREPARE, EXECUTE, WAIT, REST = 0, 1, 2, 3
FSM_STATES = ("prepare_kick", "execute_kick", "wait", "hold_rest_position")


@dataclass(frozen=True)
class KickToGoalConfig(GroundConfig):
    """Kick-to-goal parameters (thesis 3.5 where it gives them; m, s, rad, kg)."""

    VARIANTS = ("thesis", "hard")
    ARENA_LENGTHS = ('kick_distance',)
    RULES = dict(goal=point(), rest=point(), safe_distance=positive(),
                 gain_obstacle=positive(), gain_goal=positive(), gain_line=real(0.0),
                 gain_kick=positive(), kick_alpha=positive(), kick_distance=positive(),
                 kick_tolerance=positive(), impact_speed=positive(), rest_speed=positive(),
                 kick_timeout=positive(), goal_radius=positive(), out_margin=real(0.0),
                 ball_radius=positive(), ball_mass=positive(), ball_restitution=real(0.0, 1.0),
                 ball_friction=real(0.0), ball_damping=real(0.0, 1.0, lo_open=True),
                 ball_box=box(), start_gap=real(0.0), goal_bonus=real(0.0))
    min_robots = 1
    n_robots: int = 1
    duration: float = 40.0
    dt: float = 0.1  # s, the host PC's 100 ms sampling (3.5)
    n_substeps: int = 10
    arena: tuple = (0.0, 0.0, 1.60, 0.80)  # m, the field (ours)
    max_speed: float = 0.23  # m/s, 23 cm/s
    max_turn_rate: float = float(np.deg2rad(100.0))  # rad/s
    n_neighbours: int = 0  # no other robot
    n_obstacles: int = 1  # the ball
    contact_penalty: float = 0.0  # the kicks are contacts
    obstacle_activation_range: float | None = 0.10  # m, the ball is recognized within
    goal: tuple = (1.20, 0.40)  # m
    rest: tuple = (0.80, 0.30)  # m
    safe_distance: float = 0.08  # m, task a's d
    gain_obstacle: float = 1.0  # lambda_a
    gain_goal: float = 1.0  # Lambda_b = gain I
    gain_line: float = 3.0  # lambda_c1, 1/s
    gain_kick: float = 0.30  # lambda_c2, m/s (the thesis' 30 cm/s)
    kick_alpha: float = 0.8  # alpha, rad^2
    kick_distance: float = 0.12  # m, the kick point behind the ball
    kick_tolerance: float = 0.015  # m
    impact_speed: float = 0.05  # m/s, a ball faster than this has been kicked
    rest_speed: float = 0.03  # m/s, a ball slower than this has stopped
    kick_timeout: float = 3.0  # s
    goal_radius: float = 0.10  # m
    out_margin: float = 0.05  # m, from the arena's edges
    ball_radius: float = 0.02  # m
    ball_mass: float = 0.03  # kg
    ball_restitution: float = 0.6  # against the robot
    ball_friction: float = 0.5
    ball_damping: float = 0.5  # fraction of the ball's velocity kept after 1 s
    ball_box: tuple = (0.50, 0.15, 0.95, 0.65)  # m, where the ball starts
    start_gap: float = 0.15  # m, the ball's least start distance from the robot
    goal_bonus: float = 10.0  # reward per goal

    def __post_init__(self):
        super().__post_init__()
        check_single_robot(self)
        a, bb = self.arena, self.ball_box
        if not (a[0] < bb[0] and a[1] < bb[1] and bb[2] < a[2] and bb[3] < a[3]):
            raise ValueError(f"ball_box: {bb} must lie inside the arena {a}")
        if not (a[0] < self.rest[0] < a[2] and a[1] < self.rest[1] < a[3]):
            raise ValueError(f"rest: {self.rest} must lie inside the arena {a}")


class KickToGoalScenario(Scenario):
    """Kick-to-goal hooks on a batch of B environments (see the module docstring)."""

    name = "kick_to_goal"
    config_cls = KickToGoalConfig
    variant_defaults = {"thesis": {}, "hard": {}}
    n_features = 10
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("to_ball", 2), ("to_kick_point", 2), ("ball_to_goal", 2), ("fsm_state", 4))
    reward_weights = {"obstacle": 1.0, "ball_goal": 1.0, "robot_target": 0.1}
    error_scales = {"obstacle": 0.02, "ball_goal": 0.5, "robot_target": 0.5}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        self.goal = np.asarray(cfg.goal, float)
        self.rest = np.asarray(cfg.rest, float)
        B = self.n_envs
        self.obstacle = ObstacleAvoidance(np.full((B, 1, 2), FAR), safe_distance=cfg.safe_distance,
                                          activation_range=cfg.obstacle_activation_range,
                                          avoid_robots=False, gain=cfg.gain_obstacle)
        self.move = ExecuteKick(gain=cfg.gain_goal)
        self.state = np.zeros(B, dtype=np.int64)
        self.goals = np.zeros(B, dtype=np.int64)
        self.kicks = np.zeros(B, dtype=np.int64)
        self.new_goals = np.zeros(B, dtype=np.int64)
        self.kick_start = np.zeros(B)
        self.hold = np.zeros((B, 2))  # where the robot waits
        self._in_goal = np.zeros(B, dtype=bool)

    # hooks --------------------------------------------------------------------------------
    def layout(self):
        """The field and the ball (see the module docstring)."""
        cfg = self.cfg
        return Layout(self.arena(), ball=cfg.ball_radius, ball_mass=cfg.ball_mass,
                      ball_elasticity=cfg.ball_restitution, ball_friction=cfg.ball_friction,
                      ball_damping=cfg.ball_damping, robot_elasticity=1.0)

    def initial_state(self, rng):
        """The robot at ``rest`` with a uniform heading, then the ball uniform in ``ball_box``.

        The ball is redrawn until it is ``start_gap`` from the robot.
        """
        cfg = self.cfg
        h = rng.uniform(-np.pi, np.pi)
        x0, y0, x1, y1 = cfg.ball_box
        for _ in range(1000):
            q = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if np.hypot(*(q - self.rest)) >= cfg.start_gap:
                return self.rest[None].copy(), np.array([h]), q
        raise ValueError(f"ball_box: no ball start {cfg.start_gap} m from the robot found in "
                         f"1000 draws; widen ball_box or lower start_gap")

    def reset(self, envs):
        """Prepare kick, no goal, no kick."""
        self.state[envs] = PREPARE
        self.goals[envs] = 0
        self.kicks[envs] = 0
        self.new_goals[envs] = 0
        self._in_goal[envs] = False

    def _field(self, ball):
        """(B,) whether each ball is still in the field (``out_margin`` from the edges)."""
        x0, y0, x1, y1 = self.cfg.arena
        m = self.cfg.out_margin
        return ((ball[:, 0] > x0 + m) & (ball[:, 0] < x1 - m) & (ball[:, 1] > y0 + m)
                & (ball[:, 1] < y1 - m))

    def kick_point(self, ball):
        """(B, 2) the prepare-kick target behind each ball."""
        return kick_target(ball, self.goal, self.cfg.kick_distance)

    def _targets(self, p, ball):
        """(B, 2) the move-to-goal point of each env's state (execute kick: the robot itself)."""
        s = self.state[:, None]
        t = np.where(s == PREPARE, self.kick_point(ball), p)
        t = np.where(s == WAIT, self.hold, t)
        return np.where(s == REST, self.rest, t)

    def events(self, sim, envs):
        """The supervisor's transitions (module docstring), from the measured snapshot."""
        cfg = self.cfg
        snap = sim.snap
        p, ball = snap.positions[:, 0], snap.ball
        speed = np.hypot(*snap.ball_velocity.T)
        in_goal = np.hypot(*(ball - self.goal).T) < cfg.goal_radius
        entered = envs & in_goal & ~self._in_goal
        self.new_goals = np.where(envs, entered.astype(np.int64), 0)
        self.goals += entered
        self._in_goal = np.where(envs, in_goal, self._in_goal)
        st = self.state.copy()
        done = envs & (in_goal | ~self._field(ball))
        near = np.hypot(*(p - self.kick_point(ball)).T) < cfg.kick_tolerance
        go = envs & (st == PREPARE) & near
        hit = envs & (st == EXECUTE) & (speed > cfg.impact_speed)
        late = envs & (st == EXECUTE) & ~hit & (sim.time - self.kick_start > cfg.kick_timeout)
        again = envs & (st == WAIT) & (speed < cfg.rest_speed)
        st = np.where(go, EXECUTE, st)
        st = np.where(hit, WAIT, st)
        st = np.where(late | again, PREPARE, st)
        st = np.where(done, REST, st)
        self.kick_start = np.where(go, sim.time, self.kick_start)
        self.hold = np.where((hit & ~done)[:, None], p, self.hold)
        self.kicks += hit
        self.state = np.where(envs, st, self.state)

    def stack(self, snap):
        """Task a (the ball, when perceived), then b or c (:class:`ExecuteKick`)."""
        cfg = self.cfg
        p, ball = snap.positions[:, 0], snap.ball
        kicking = self.state == EXECUTE
        target = self._targets(p, ball)
        seen = ~kicking & in_advancing_direction(p, ball, target - p)
        self.obstacle.set_obstacles(points=np.where(seen[:, None], ball, FAR)[:, None, :])
        vc = kick_velocity(p, ball, self.goal, cfg.gain_line, cfg.gain_kick, cfg.kick_alpha)
        vc = np.where(kicking[:, None], vc, 0.0)
        self.move.kicking = kicking
        return [(self.obstacle, None), (self.move, target, vc)]

    def errors(self, snap):
        """Task errors (B,) m.

        The intrusion into the ball's safe distance (outside execute kick), the ball's distance
        to the goal and the robot's to its state's point.
        """
        p, ball = snap.positions[:, 0], snap.ball
        kicking = self.state == EXECUTE
        d = np.hypot(*(p - ball).T)
        return {"obstacle": np.where(kicking, 0.0, np.maximum(0.0, self.cfg.safe_distance - d)),
                "ball_goal": np.hypot(*(ball - self.goal).T),
                "robot_target": np.hypot(*(self._targets(p, ball) - p).T)}

    def feature_bounds(self, box):
        """The state one-hot in [0, 1]; the ball's offsets stay infinite (nothing certainly
        bounds the ball's speed, hence its position)."""
        lo, hi = super().feature_bounds(box)
        lo[6:10], hi[6:10] = 0.0, 1.0
        return lo, hi

    def agent_features(self, snap):
        """(B, 1, 10): ball - p, kick point - p, goal - ball, the state one-hot."""
        p, ball = snap.positions[:, 0], snap.ball
        onehot = np.eye(4)[self.state]
        return self.pack_features(snap, ball - p, self.kick_point(ball) - p, self.goal - ball,
                                  onehot)

    def reward(self, m):
        """The default shaping plus ``goal_bonus`` per goal scored this step."""
        return super().reward(m) + self.cfg.goal_bonus * self.new_goals

    def success(self, m):
        """(B,) a goal has been scored this episode."""
        return self.goals > 0

    def target(self, snap):
        """No escorted target (the ball is the obstacle of task a and the kicked object)."""
        return None

    @property
    def safety_radius(self):
        """No robot-robot distance (one robot): 0, nothing drawn around the robot."""
        return 0.0

    def info(self, sim):
        """``fsm_state``, ``goals``, ``kicks``, ``ball_position``, ``kick_point``."""
        ball = sim.true_snap.ball
        return {"fsm_state": self.state.copy(), "goals": self.goals.copy(),
                "kicks": self.kicks.copy(), "ball_position": ball.copy(),
                "kick_point": self.kick_point(sim.snap.ball)}

    def draw_extras(self, b):
        """The goal (and its radius) and the rest position; no barycenter."""
        return {"targets": [self.goal, self.rest], "circle": (self.goal, self.cfg.goal_radius),
                "barycenter": False, "legend": {"target": "goal, rest point", "circle": "goal area",
                                                "circles": "ball safe distance",
                                                "path": "ball to goal"}}

    def draw_state(self, sim, b):
        """The ball's safety circle, the kick point and the supervisor's state."""
        ball = sim.true_snap.ball[b]
        return {"circles": [(ball, self.cfg.safe_distance)],
                "path": np.asarray([ball, self.goal]),
                "text": f"t = {sim.time[b]:.1f} s  {FSM_STATES[self.state[b]]}  "
                        f"goals {int(self.goals[b])}"}
