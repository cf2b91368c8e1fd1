"""Pymunk world of a ground mission, in metres and seconds (the only module that touches Pymunk).

Robots are dynamic circles (Khepera II: radius 0.04 m) whose velocity and angular velocity are
*set* every physics sub-step from the drive model (velocity-controlled platforms: the wheel PID of
the Khepera is much faster than the 0.1 s control period), so contacts are resolved by Pymunk but
cannot be pushed through. Point and segment obstacles and the arena walls are static shapes on the
space's static body; the ball (the thesis' tennis ball) is a dynamic circle that rolls with linear
damping, can be hit by the robots, and can be driven along a scripted velocity.

Pymunk's defaults are pixel-scale; here ``collision_slop`` is 0.5 mm and gravity is zero (the arena
is seen from above). Bodies are read and written through :mod:`pymunk.batch` (one C call for all
bodies), never through a per-body Python loop; between the physics sub-steps of a control step
only the ball's own velocity is read back (the robots' are imposed). Contacts are counted with
``Space.on_collision`` ``begin`` callbacks into per-world counters.
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as pb

from .pmbuffer import ContactCounter, OwnedBuffer

__all__ = ["World", "ROBOT", "OBSTACLE", "BALL", "WALL", "WALL_RADIUS", "wall_segments"]

ROBOT, OBSTACLE, BALL, WALL = 1, 2, 3, 4
_VEL_FIELDS = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
_STATE_FIELDS = (pb.BodyFields.BODY_ID | pb.BodyFields.ANGLE | pb.BodyFields.POSITION
                 | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY)
_STATE_LAYOUT = pb.get_body_layout(_STATE_FIELDS)
_VEL_LAYOUT = pb.get_body_layout(_VEL_FIELDS)
# record strides and field offsets, looked up once (Layout computes them on every access)
_STATE_STRIDE = _STATE_LAYOUT.float_stride
_SA0 = _STATE_LAYOUT[pb.BodyFields.ANGLE][0]
_SP0 = _STATE_LAYOUT[pb.BodyFields.POSITION][0]
_SV0 = _STATE_LAYOUT[pb.BodyFields.VELOCITY][0]
_VEL_STRIDE = _VEL_LAYOUT.float_stride
_V0 = _VEL_LAYOUT[pb.BodyFields.VELOCITY][0]
_W0 = _VEL_LAYOUT[pb.BodyFields.ANGULAR_VELOCITY][0]


#: radius (m) of the wall segments: thick, so that a velocity-imposed robot driven into a wall
#: cannot pass through it (Chipmunk resolves a contact of an imposed-velocity body only through
#: its position correction, with a steady penetration of about v dt / beta, beta = 0.061 at
#: 0.01 s: 6.6 cm at 0.40 m/s, more than a thin wall's 1 cm plus the robot's 4 cm)
WALL_RADIUS = 0.20
_WALL_FACE = 0.01  # m, the walls' inner faces lie this far inside the arena rectangle


def wall_segments(arena) -> list:
    """The four wall segments (axes) of the rectangle ``arena = (xmin, ymin, xmax, ymax)`` m, of
    radius :data:`WALL_RADIUS`: their inner faces lie 0.01 m inside the rectangle (the faces of
    1 cm-radius segments on its sides), their bodies outside, overlapping at the corners."""
    x0, y0, x1, y1 = map(float, arena)
    c = _WALL_FACE - WALL_RADIUS  # the axes' offset inward (negative: outward)
    e = WALL_RADIUS - _WALL_FACE  # how far the axes reach past the inner corners
    return [((x0 - e, y0 + c), (x1 + e, y0 + c)), ((x1 - c, y0 - e), (x1 - c, y1 + e)),
            ((x1 + e, y1 - c), (x0 - e, y1 - c)), ((x0 + c, y1 + e), (x0 + c, y0 - e))]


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
        self._buf = OwnedBuffer()
        for other, key in ((ROBOT, "robot_robot"), (OBSTACLE, "robot_obstacle"), (BALL, "robot_ball"),
                           (WALL, "robot_wall")):
            self.space.on_collision(ROBOT, other, begin=ContactCounter(self.contacts, key))
        self._dirty = True

    # copy / pickle: the Pymunk space is Pymunk's own copy (not bit for bit once bodies touch: see
    # nsb_gym.envs.core.pmbuffer; the environments copy by replay); the batch buffers are C
    # memory and are made again
    def __getstate__(self):
        d = self.__dict__.copy()
        d["_buf"], d["_step_recs"], d["_step_bufs"], d["_dirty"] = None, None, [], True
        return d

    def __setstate__(self, d):
        self.__dict__.update(d)
        self._buf = OwnedBuffer()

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
        """Walls around the rectangle ``arena = (xmin, ymin, xmax, ymax)`` m (see
        :func:`wall_segments`)."""
        self.add_segments(wall_segments(arena), radius=WALL_RADIUS, collision_type=WALL)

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
            x, y = map(float, position)
            body.position = (x, y)
            body.angle = float(heading)
            body.velocity = (0.0, 0.0)
            body.angular_velocity = 0.0
            self.space.add(body, self._robot_shapes[i])
            self.alive[i] = True
            self._dirty = True

    # ------------------------------------------------------------------ batch I/O
    def _refresh_order(self):
        buf = OwnedBuffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp)
        where = {int(b): k for k, b in enumerate(ids)}
        self._n_records = len(ids)
        rows = np.array([where[self.robots[i].id] for i in np.flatnonzero(self.alive)], dtype=np.intp)
        self._robot_rows = rows
        # a contiguous run of records in robot order is indexed by a slice (cheaper, same rows)
        if rows.size and np.array_equal(rows, np.arange(rows[0], rows[0] + rows.size)):
            self._robot_index = slice(int(rows[0]), int(rows[0]) + rows.size)
        else:
            self._robot_index = rows
        self._ball_row = where[self.ball.id] if self.ball is not None else -1
        self._step_recs, self._step_bufs = None, []
        self._dirty = False

    def read(self):
        """Return (positions (n_alive, 2), headings (n_alive,), velocities (n_alive, 2)) of the live
        robots in robot order, plus the ball's (position, velocity) or (None, None)."""
        if self._dirty:
            self._refresh_order()
        self._buf.clear()
        pb.get_space_bodies(self.space, _STATE_FIELDS, self._buf)
        rec = np.frombuffer(self._buf.float_buf(), dtype=np.float64).reshape(-1, _STATE_STRIDE)
        r = rec[self._robot_index]
        b = self._ball_row
        ball = (rec[b, _SP0:_SP0 + 2].copy(), rec[b, _SV0:_SV0 + 2].copy()) if b >= 0 else (None, None)
        return r[:, _SP0:_SP0 + 2].copy(), r[:, _SA0].copy(), r[:, _SV0:_SV0 + 2].copy(), ball

    def _buffers(self, k):
        """(k, records, 3) velocity records and one batch buffer exported on each record block,
        kept while the set of bodies is unchanged."""
        recs = self._step_recs
        if recs is None or recs.shape[0] != k:
            recs = self._step_recs = np.zeros((k, self._n_records, _VEL_STRIDE))
            self._step_bufs = []
            for block in recs:
                buf = OwnedBuffer()
                buf.set_float_buf(block.reshape(-1))
                self._step_bufs.append(buf)
        return recs, self._step_bufs

    def run(self, velocities, omegas, ball_velocities=None):
        """``k`` physics steps, step ``s`` with the live robots' velocities ``velocities[s]`` (k,
        n_alive, 2) m/s and angular rates ``omegas[s]`` (k, n_alive) rad/s imposed; the ball keeps
        its own velocity unless ``ball_velocities[s]`` (a (2,) m/s or None) overrides it.

        Every step writes all bodies' velocities in one :func:`pymunk.batch.set_space_bodies`
        call; only the ball's current velocity is read back in between."""
        if self._dirty:
            self._refresh_order()
        k = velocities.shape[0]
        recs, bufs = self._buffers(k)
        rows = self._robot_index
        recs[:, rows, _V0:_V0 + 2] = velocities
        recs[:, rows, _W0] = omegas
        b, ball, space, dt = self._ball_row, self.ball, self.space, self.dt_physics
        for s in range(k):
            if b >= 0:
                bv = None if ball_velocities is None else ball_velocities[s]
                row = recs[s, b]
                if bv is None:
                    row[_V0], row[_V0 + 1] = ball.velocity
                else:
                    row[_V0:_V0 + 2] = bv
                row[_W0] = ball.angular_velocity
            pb.set_space_bodies(space, _VEL_FIELDS, bufs[s])
            space.step(dt)

    def push_ball(self, velocity):
        """Give the ball ``velocity`` (2,) m/s (a push by hand)."""
        if self.ball is not None:
            self.ball.velocity = tuple(map(float, velocity))
