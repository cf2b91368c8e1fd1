"""Pymunk world of a ground mission, in metres and seconds (the only module that touches Pymunk).

Robots are dynamic circles (Khepera II: radius 0.04 m) whose velocity and angular velocity are
*set* every physics sub-step from the drive model (velocity-controlled platforms: the wheel PID of
the Khepera is much faster than the 0.1 s control period), so contacts are resolved by Pymunk but
cannot be pushed through. Point and segment obstacles and the arena walls are static shapes on the
space's static body; the ball (the thesis' tennis ball) is a dynamic circle that rolls with linear
damping, can be hit by the robots, and can be driven along a scripted velocity.

Pymunk's defaults are pixel-scale; here ``collision_slop`` is 0.5 mm and gravity is zero (the arena
is seen from above). Bodies are read and written through :mod:`pymunk.batch` (one C call for all
bodies), never through a per-body Python loop. Contacts are counted with ``Space.on_collision``
``begin`` callbacks into per-world counters.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pb

__all__ = ["World", "ROBOT", "OBSTACLE", "BALL", "WALL"]

ROBOT, OBSTACLE, BALL, WALL = 1, 2, 3, 4
_VEL_FIELDS = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_STATE_FIELDS = (pb.BodyFields.BODY_ID | pb.BodyFields.ANGLE | pb.BodyFields.POSITION
                 | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY)
_STATE_LAYOUT = pb.get_body_layout(_STATE_FIELDS)
_VEL_LAYOUT = pb.get_body_layout(_VEL_FIELDS)


class World:
    """A fresh Pymunk space with robots, static obstacles, walls and an optional ball.

    Args:
        dt_physics: physics step, s.
        robot_radius: robot disc radius, m.
        ball_damping: fraction of the ball's velocity kept after 1 s of rolling.
        collision_slop: allowed overlap, m.
    """

    def __init__(self, dt_physics=0.01, robot_radius=0.04, ball_damping=0.6, collision_slop=5e-4):
        self.dt_physics = float(dt_physics)
        self.robot_radius = float(robot_radius)
        self.space = pymunk.Space()
        self.space.gravity = (0.0, 0.0)
        self.space.collision_slop = float(collision_slop)
        self.space.iterations = 10
        # Space damping only matters for the ball: robot velocities are imposed every sub-step.
        self.space.damping = float(ball_damping)
        self.robots: list[pymunk.Body] = []
        self._robot_shapes: list[pymunk.Circle] = []
        self.alive = np.zeros(0, dtype=bool)
        self.ball: pymunk.Body | None = None
        self.ball_radius = 0.0
        self.contacts = {"robot_robot": 0, "robot_obstacle": 0, "robot_ball": 0, "robot_wall": 0}
        self._buf = pb.Buffer()
        for other, key in ((ROBOT, "robot_robot"), (OBSTACLE, "robot_obstacle"), (BALL, "robot_ball"),
                           (WALL, "robot_wall")):
            self.space.on_collision(ROBOT, other, begin=self._counter(key))
        self._dirty = True

    def _counter(self, key):
        def begin(arbiter, space, data):
            self.contacts[key] += 1
        return begin

    # ------------------------------------------------------------------ building
    def add_robots(self, positions, headings, mass=0.08):
        """Add robots at ``positions`` (n, 2) m with ``headings`` (n,) rad."""
        r = self.robot_radius
        for (x, y), th in zip(np.asarray(positions, float), np.asarray(headings, float)):
            body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, r))
            body.position = (float(x), float(y))
            body.angle = float(th)
            shape = pymunk.Circle(body, r)
            shape.collision_type = ROBOT
            shape.friction = 0.5
            shape.elasticity = 0.0
            self.space.add(body, shape)
            self.robots.append(body)
            self._robot_shapes.append(shape)
        self.alive = np.ones(len(self.robots), dtype=bool)
        self._dirty = True

    def add_points(self, points, radius):
        """Static round obstacles of ``radius`` m at ``points`` (k, 2) m."""
        for x, y in np.asarray(points, float).reshape(-1, 2):
            s = pymunk.Circle(self.space.static_body, float(radius), (float(x), float(y)))
            s.collision_type = OBSTACLE
            self.space.add(s)

    def add_segments(self, segments, radius=0.005, collision_type=OBSTACLE):
        """Static segment obstacles (k, 2, 2) m, thickness ``2 * radius``."""
        for a, b in np.asarray(segments, float).reshape(-1, 2, 2):
            s = pymunk.Segment(self.space.static_body, tuple(a), tuple(b), float(radius))
            s.collision_type = collision_type
            s.friction = 0.5
            self.space.add(s)

    def add_walls(self, arena):
        """Walls around the rectangle ``arena = (xmin, ymin, xmax, ymax)`` m."""
        x0, y0, x1, y1 = map(float, arena)
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        segs = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
        self.add_segments(segs, radius=0.01, collision_type=WALL)

    def add_ball(self, position, radius=0.033, mass=0.057):
        """The dynamic ball (tennis ball: radius 0.033 m, 57 g)."""
        body = pymunk.Body(mass, pymunk.moment_for_circle(mass, 0.0, radius))
        body.position = tuple(map(float, position))
        shape = pymunk.Circle(body, radius)
        shape.collision_type = BALL
        shape.elasticity = 0.3
        shape.friction = 0.3
        self.space.add(body, shape)
        self.ball, self.ball_radius = body, float(radius)
        self._dirty = True

    # ------------------------------------------------------------------ robot loss
    def remove_robot(self, i: int):
        """Take robot ``i`` out of the space (a lost robot); its body is kept for restoring."""
        if self.alive[i]:
            self.space.remove(self.robots[i], self._robot_shapes[i])
            self.alive[i] = False
            self._dirty = True

    def restore_robot(self, i: int, position, heading):
        """Put robot ``i`` back at ``position`` with ``heading``, at rest."""
        if not self.alive[i]:
            body = self.robots[i]
            body.position = tuple(map(float, position))
            body.angle = float(heading)
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
            self.space.add(body, self._robot_shapes[i])
            self.alive[i] = True
            self._dirty = True

    # ------------------------------------------------------------------ batch I/O
    def _refresh_order(self):
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        where = {int(b): k for k, b in enumerate(ids)}
        self._n_records = len(ids)
        self._robot_rows = np.array([where[self.robots[i].id] for i in np.flatnonzero(self.alive)],
                                    dtype=np.intp)
        self._ball_row = where[self.ball.id] if self.ball is not None else -1
        self._dirty = False

    def read(self):
        """Return (positions (n_alive, 2), headings (n_alive,), velocities (n_alive, 2)) of the live
        robots in robot order, plus the ball's (position, velocity) or (None, None)."""
        if self._dirty:
            self._refresh_order()
        self._buf.clear()
        pb.get_space_bodies(self.space, _STATE_FIELDS, self._buf)
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, _STATE_LAYOUT.float_stride)
        a0 = _STATE_LAYOUT[pb.BodyFields.ANGLE][0]
        p0 = _STATE_LAYOUT[pb.BodyFields.POSITION][0]
        v0 = _STATE_LAYOUT[pb.BodyFields.VELOCITY][0]
        r = rec[self._robot_rows]
        ball = (rec[self._ball_row, p0:p0 + 2].copy(), rec[self._ball_row, v0:v0 + 2].copy()) \
            if self._ball_row >= 0 else (None, None)
        return r[:, p0:p0 + 2].copy(), r[:, a0].copy(), r[:, v0:v0 + 2].copy(), ball

    def step(self, velocities, omegas, ball_velocity=None):
        """One physics step with the live robots' velocities (n_alive, 2) m/s and angular rates
        (n_alive,) rad/s imposed; ``ball_velocity`` (2,) m/s overrides the ball's if given."""
        if self._dirty:
            self._refresh_order()
        self._buf.clear()
        pb.get_space_bodies(self.space, _VEL_FIELDS, self._buf)
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(
            -1, _VEL_LAYOUT.float_stride).copy()
        v0 = _VEL_LAYOUT[pb.BodyFields.VELOCITY][0]
        w0 = _VEL_LAYOUT[pb.BodyFields.ANGULAR_VELOCITY][0]
        rows = self._robot_rows
        rec[rows, v0:v0 + 2] = velocities
        rec[rows, w0] = omegas
        if ball_velocity is not None and self._ball_row >= 0:
            rec[self._ball_row, v0:v0 + 2] = ball_velocity
        out = pb.Buffer()
        out.set_float_buf(rec.reshape(-1))
        pb.set_space_bodies(self.space, _VEL_FIELDS, out)
        self.space.step(self.dt_physics)

    def push_ball(self, velocity):
        """Give the ball ``velocity`` (2,) m/s (a push by hand)."""
        if self.ball is not None:
            self.ball.velocity = tuple(map(float, velocity))
