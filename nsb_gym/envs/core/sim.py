"""The simulation core behind both APIs: one mission run (world, scenario, drive, metrics, expert).

:class:`MissionSim` is not an environment API; :class:`~nsb_gym.envs.core.parallel.NSBParallelEnv`
(PettingZoo) and :class:`~nsb_gym.envs.core.centralized.CentralizedEnv` (Gymnasium) are thin
adapters over it, so both run exactly the same mission.

Control loop of one step (period ``dt``, default 0.1 s):

1. the action of each live robot is a planar velocity reference in [-1, 1]^2 scaled by
   ``max_speed`` (world frame), norm-saturated at ``max_speed``;
2. the command link: with ``packet_loss`` a robot keeps its previous command, ``command_delay``
   holds commands back by whole steps, and ``command_period`` (e.g. the thesis' 0.12 s) sets when a
   new command reaches the wheels, independently of the 0.1 s measurement period;
3. the drive model turns the reference into (v, omega) with the point-offset heading controller of
   :mod:`nsb_gym.controllers.unicycle` (from the *measured* heading, held during the period),
   saturated at 0.40 m/s and 180 deg/s and optionally quantized; ``drive="holonomic"`` applies the
   reference directly;
4. ``n_substeps`` physics steps with those velocities imposed (heading integrated in closed form);
5. the state is read back, the mission schedule runs, and :class:`StepMetrics` are computed once.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from ...controllers import METHODS, combine
from ...controllers.obstacle import _DENSE_ROBOTS_MAX as _DENSE_MAX
from ...controllers.obstacle import closest_obstacles
from ...controllers.unicycle import point_offset_control, quantize, saturate_unicycle
from .batch_sim import _saturate_uniform  # the batched rule serves (n, 2) too: one rule
from .geometry import check_inside
from .observe import kd_neighbours, pair_sq_distances
from .scenario import Snapshot, StepMetrics
from . import model_errors
from .world import World

__all__ = ["MissionSim"]


def _saturate_rows(v, max_speed):
    """:func:`~nsb_gym.controllers.saturate` (per robot) of a float64 (n, 2) array with a scalar
    ``max_speed``, the same arithmetic without the input checks (hot loop); rows within the
    limit are scaled by exactly 1, so when no row exceeds it ``v`` is returned as it is."""
    norm = np.sqrt(np.einsum("ij,ij->i", v, v))
    over = norm > max_speed
    if not over.any():
        return v
    scale = np.minimum(1.0, np.divide(max_speed, norm, out=np.ones_like(norm), where=over))
    return v * scale[:, None]


class MissionSim:
    """One mission run. Created per environment; :meth:`reset` rebuilds the Pymunk space."""

    def __init__(self, scenario):
        self.scenario = scenario
        self.cfg = scenario.cfg
        self.n = self.cfg.n_robots
        self.world = None
        self.rng = np.random.default_rng()
        self.time = 0.0
        self.steps = 0
        self._pair_p = self._pair_d2 = None
        self._kd_p = self._kd_k = self._kd = None
        self.expert_states = None  # (snapshot, {id(task): state}) of the last expert evaluation

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator):
        """Fresh world from the config and ``rng`` (the env's only generator)."""
        cfg = self.cfg
        self.rng = rng
        self.world = World(dt_physics=cfg.dt_physics, robot_radius=cfg.robot_radius)
        self.world.add_walls(self.scenario.arena())
        self.points, self.point_radius = np.zeros((0, 2)), 0.0
        self.segments, self.segment_radius = np.zeros((0, 2, 2)), 0.005
        self.ball_script = None  # callable t -> (2,) ball velocity, or None
        pos, head = self.scenario.build(self, rng)
        check_inside(pos, self.scenario.arena(), cfg.robot_radius)
        self.drift_angle, self.gains = model_errors.draw(cfg, rng, self.n)
        self.lag_v, self.lag_w = np.zeros((self.n, 2)), np.zeros(self.n)  # velocity_lag state
        self.world.add_robots(pos, head)
        self.time, self.steps = 0.0, 0
        self.cmd_v = np.zeros(self.n)
        self.cmd_w = np.zeros(self.n)
        self.cmd_u = np.zeros((self.n, 2))
        self.last_u = np.zeros((self.n, 2))
        self.queue = deque([np.zeros((self.n, 2))] * self.cfg.command_delay)
        self.action_history = np.zeros((cfg.obs_history, self.n, 2))  # newest first
        self.next_cmd_time = 0.0
        self.collisions_prev = 0
        self.refresh()
        self.scenario.events(self)
        self.metrics = self._metrics(0)
        return self.snap

    # obstacles, registered by the scenario's build() ---------------------------------------
    def add_points(self, points, radius):
        """Static round obstacles (k, 2) m of ``radius`` m; the NSB tasks see their centres."""
        self.points = np.asarray(points, float).reshape(-1, 2)
        self.point_radius = float(radius)
        self.world.add_points(self.points, radius)

    def add_segments(self, segments, radius=0.005):
        """Static segment obstacles (k, 2, 2) m."""
        self.segments = np.asarray(segments, float).reshape(-1, 2, 2)
        self.segment_radius = float(radius)
        self.world.add_segments(self.segments, radius)

    # ------------------------------------------------------------------ state
    def refresh(self):
        """Read the world and take a new measured snapshot (after physics, or after an event
        changed the world)."""
        self._read()
        self.snap = self._snapshot()
        cfg = self.cfg
        if cfg.position_noise > 0 or cfg.heading_noise > 0:
            self.true_snap = Snapshot(self.time, self.true_positions, self.true_headings,
                                      self.velocities, self.snap.alive, self.ball_position,
                                      self.ball_velocity)
        else:
            self.true_snap = self.snap

    def _read(self):
        p, th, v, (bp, bv) = self.world.read()
        self.true_positions, self.true_headings, self.velocities = p, th, v
        self.ball_position, self.ball_velocity = bp, bv

    def _snapshot(self) -> Snapshot:
        cfg, p, th = self.cfg, self.true_positions, self.true_headings
        if cfg.position_noise > 0:
            p = p + self.rng.normal(0.0, cfg.position_noise, p.shape)
        if cfg.heading_noise > 0:
            th = th + self.rng.normal(0.0, cfg.heading_noise, th.shape)
        return Snapshot(self.time, p, th, self.velocities, self.world.alive.copy(),
                        self.ball_position, self.ball_velocity)

    @property
    def alive(self) -> np.ndarray:
        """(n_robots,) bool: robots currently in the arena."""
        return self.world.alive

    def pair_sq_distances(self, p: np.ndarray) -> np.ndarray:
        """Squared robot-robot distances (n, n) of positions ``p`` (inf diagonal), computed once
        per positions array (the snapshot's, shared by the metrics and the observations)."""
        if p is not self._pair_p:
            self._pair_p, self._pair_d2 = p, pair_sq_distances(p)
        return self._pair_d2

    def kd_neighbours(self, p: np.ndarray, k: int):
        """:func:`~nsb_gym.envs.core.observe.kd_neighbours` of ``p`` (large teams), computed once
        per positions array and ``k``."""
        if p is not self._kd_p or k != self._kd_k:
            self._kd_p, self._kd_k, self._kd = p, k, kd_neighbours(p, k)
        return self._kd

    # ------------------------------------------------------------------ expert
    def expert_velocities(self, method: str = "nsb") -> np.ndarray:
        """Expert planar velocities (n_alive, 2) m/s of ``method`` from the measured snapshot,
        saturated at ``max_speed``: per robot, or with one factor for every robot if the config's
        ``expert_saturation`` is "uniform"."""
        if method not in METHODS:
            raise ValueError(f"method: unknown expert method {method!r}; expected one of {METHODS}")
        snap = self.snap
        if snap.positions.shape[0] == 0:
            return np.zeros((0, 2))
        states: dict[int, Any] = {}  # id(task): prepared state
        v = combine(snap.positions, self.scenario.stack(snap), method, _states=states)
        self.expert_states = (snap, states)  # reused by the residual projector at this snap
        sat = _saturate_uniform if self.cfg.expert_saturation == "uniform" else _saturate_rows
        return sat(np.asarray(v, dtype=np.float64), self.cfg.max_speed)

    def expert_actions(self, method: str = "nsb") -> np.ndarray:
        """Expert actions (n_robots, 2) in [-1, 1] (zeros for lost robots)."""
        a = self.expert_velocities(method) / self.cfg.max_speed
        if a.shape[0] == self.n:  # every robot in the arena
            return a
        out = np.zeros((self.n, 2))
        out[self.alive] = a
        return out

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepMetrics:
        """Advance one control period with ``actions`` (n_robots, 2) in [-1, 1] (validated)."""
        cfg, w = self.cfg, self.world
        if cfg.obs_history:  # the agents' actions as sent, newest first
            self.action_history = np.roll(self.action_history, 1, axis=0)
            self.action_history[0] = np.where(w.alive[:, None], actions, 0.0)
        # np.clip's bounds, without its dispatch (actions are finite)
        u = _saturate_rows(np.minimum(np.maximum(actions, -1.0), 1.0) * cfg.max_speed, cfg.max_speed)
        if cfg.packet_loss > 0:
            lost = self.rng.random(self.n) < cfg.packet_loss
            u[lost] = self.last_u[lost]
        alive = w.alive
        # lost robots ignore their actions: nothing is stored for replay after the return (packet
        # loss, command delay), and a restored robot starts at rest, not with a pre-loss command
        dead = ~alive
        if dead.any():
            u[dead] = 0.0
            self.cmd_v[dead], self.cmd_w[dead], self.cmd_u[dead] = 0.0, 0.0, 0.0
        self.last_u = u
        if cfg.command_delay:
            self.queue.append(u)
            u = self.queue.popleft()
        self._drive(u, alive)
        self.time = round(self.time + cfg.dt, 9)
        self.steps += 1
        self.refresh()
        self.scenario.events(self)
        total = sum(w.contacts.values())
        new = total - self.collisions_prev
        self.collisions_prev = total
        self.metrics = self._metrics(new)
        return self.metrics

    def _drive(self, u, alive):
        """The ``n_substeps`` physics steps of one period: commands latched on the command
        schedule, velocities of every sub-step from the drive model, one world run."""
        cfg = self.cfg
        head = self.snap.headings  # measured heading, held over the period
        period = cfg.command_period or cfg.dt
        dtp = cfg.dt_physics
        k_sub = cfg.n_substeps
        times = [self.time + k * dtp for k in range(k_sub)]
        # sub-steps before ``first`` run the previous command, the others the new one (a second
        # latch in the same period would store the same command again)
        first = k_sub
        for k, t in enumerate(times):
            if t + 1e-9 >= self.next_cmd_time:
                if first == k_sub:
                    old = self._commands(alive)
                    self._latch(u[alive], head)
                    first = k
                self.next_cmd_time += period
        cur = self._commands(alive)
        if first == k_sub:
            old = cur
        na = int(np.count_nonzero(alive))
        if cfg.drive == "holonomic":
            vel = np.empty((k_sub, na, 2))
            vel[:first], vel[first:] = old[0], cur[0]
            omega = np.zeros((k_sub, na))
        else:
            speed, omega = np.empty((k_sub, na)), np.empty((k_sub, na))
            speed[:first], speed[first:] = old[0], cur[0]
            omega[:first], omega[first:] = old[1], cur[1]
            # heading at each sub-step: theta_{k+1} = theta_k + dtp omega_k (a sequential sum)
            theta = np.empty((k_sub, na))
            theta[0] = self.true_headings
            np.multiply(dtp, omega[:-1], out=theta[1:])
            np.add.accumulate(theta, axis=0, out=theta)
            mid = theta + 0.5 * dtp * omega
            vel = np.empty((k_sub, na, 2))
            np.multiply(speed, np.cos(mid), out=vel[..., 0])
            np.multiply(speed, np.sin(mid), out=vel[..., 1])
        if cfg.velocity_lag > 0 or cfg.gain_spread > 0 or cfg.drift_speed > 0:  # model errors
            vel, omega, lv, lw = model_errors.apply(
                cfg, dtp, vel, omega, np.asarray(times), self.drift_angle, self.gains[alive],
                self.lag_v[alive], self.lag_w[alive])
            self.lag_v[~alive], self.lag_w[~alive] = 0.0, 0.0
            self.lag_v[alive], self.lag_w[alive] = lv, lw
        script = self.ball_script
        ball_v = [script(t) for t in times] if script is not None else None
        self.world.run(vel, omega, ball_v)

    def _commands(self, alive):
        """The live robots' current wheel commands: (cmd_u,) (holonomic) or (cmd_v, cmd_w)."""
        if self.cfg.drive == "holonomic":
            return (self.cmd_u[alive],)
        return self.cmd_v[alive], self.cmd_w[alive]

    def _latch(self, u_alive, head):
        """A new command reaches the wheels: store (v, omega) (unicycle) or the velocity (holonomic)."""
        cfg, alive = self.cfg, self.world.alive
        if cfg.drive == "holonomic":
            self.cmd_u[alive] = u_alive
            return
        v, w = point_offset_control(u_alive, head, cfg.heading_offset)
        v, w = saturate_unicycle(v, w, cfg.max_speed, cfg.max_turn_rate)
        if cfg.wheel_quantization:
            v, w = quantize(v, 0.008), quantize(w, np.deg2rad(9.0))
        self.cmd_v[alive] = v
        self.cmd_w[alive] = w

    # ------------------------------------------------------------------ metrics
    def min_separation(self) -> float:
        """Smallest surface-to-surface gap (m) between two live robots or a robot and a point
        obstacle, a segment obstacle or the ball; walls excluded; inf if there is nothing."""
        p, r = self.true_positions, self.cfg.robot_radius
        best = np.inf
        if p.shape[0] == 0:
            return best
        if 1 < p.shape[0] <= _DENSE_MAX:
            # the smallest entry of the pairwise table the observations share (sqrt is monotone)
            best = min(best, float(np.sqrt(self.pair_sq_distances(p).min())) - 2 * r)
        elif p.shape[0] > 1:
            # the k-d tree query the observations make (its second column: the nearest other
            # robot, or a coincident one), so one tree serves both
            k = max(2, min(self.cfg.n_neighbours, p.shape[0] - 1) + 1)
            d = self.kd_neighbours(p, k)[0][:, 1]
            best = min(best, float(d.min()) - 2 * r)
        if self.points.shape[0]:
            c = closest_obstacles(p, points=self.points, avoid_robots=False)
            best = min(best, float(c.dist.min()) - r - self.point_radius)
        if self.segments.shape[0]:
            c = closest_obstacles(p, segments=self.segments, avoid_robots=False)
            best = min(best, float(c.dist.min()) - r - self.segment_radius)
        if self.ball_position is not None:
            d = np.sqrt(((p - self.ball_position) ** 2).sum(1)).min()
            best = min(best, float(d) - r - self.world.ball_radius)
        return best

    def _metrics(self, new_contacts: int) -> StepMetrics:
        # task errors (and so reward and success) are those of the true state; the controllers and
        # the observations see the measured one
        errors = self.scenario.errors(self.true_snap)
        m = StepMetrics(self.time, errors, int(new_contacts), int(sum(self.world.contacts.values())),
                        self.min_separation(), False)
        ok = bool(self.scenario.success(m))
        return StepMetrics(m.time, m.errors, m.new_contacts, m.collisions, m.min_separation, ok)

    @property
    def truncated(self) -> bool:
        """True once ``duration`` of simulated time has elapsed."""
        return self.steps >= self.cfg.max_steps
