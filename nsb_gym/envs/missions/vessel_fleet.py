r"""Fleet of marine surface vessels: obstacle avoidance - barycenter - V formation (thesis 5.1).

Description
    Seven surface vessels (the 3-DOF model (2.14) with the thesis' M and N, 5.9-5.10) sail in a
    current. The NSB supervisor gives each vessel a planar velocity; each vessel's adaptive
    backstepping maneuvering controller (5.3-5.8) turns it into surge force, sway force and yaw
    torque, saturated as the tugboat's thrusters are (Fig. 5.3: no sway force above 2 m/s), and
    estimates the current. Embodiment: :class:`~nsb_gym.envs.core.embodiment.Vessel`. Frame: NED,
    x North, y East, headings from North toward East, metres and seconds.

Tasks, highest priority first (5.1.5)
    1. :class:`~nsb_gym.controllers.ObstacleAvoidance`: 60 m from obstacles and the other
       vessels, active only under 60 m, the closest first;
    2. :class:`~nsb_gym.controllers.Barycenter` on the fifth-order polynomial [0, 0] -> [800, 0]
       m over 700 s with zero end velocities (its velocity fed forward), Lambda_b = 0.1 I2;
    3. :class:`~nsb_gym.controllers.RigidFormation`, a V around the barycenter, Lambda_f =
       0.1 I14.

    End of mission (5.1.5): once the trajectory is over and the fleet is near its final
    configuration (``hold_barycenter``, ``hold_formation``), each vessel's velocity reference
    becomes 0 and its heading reference points against its estimated current; it keeps its place
    with its main propellers (``end_hold=False`` switches the rule off).

Variants
    ``"fjord"`` (default, scenario A, Figs. 5.8-5.9): a bottleneck (two coasts as segments,
    320 m apart at the narrows) and a small point obstacle after it.
    ``"obstacle_field"`` (scenario B, Figs. 5.10-5.11): a field of point obstacles on the way.
    ``"hard"``: "fjord" with GPS noise (2 m, 1 deg), a current whose magnitude varies slowly
    (+-30 %, period 600 s) and is not constant, and a first-order actuator lag (2 s).
    The thesis does not print its obstacles' coordinates; ours are in :data:`FJORD_SEGMENTS`,
    :data:`FJORD_POINTS` and :data:`FIELD_POINTS`. The start is the V around [0, 0] m heading
    North, at rest, with a random perturbation of ``start_noise`` m from the seed.

Agent features (entries 10-13): barycenter error (2, m, shared) and the agent's own formation
error (2, m).

Info: ``current_estimate`` (3,) N, the fleet's mean estimate of the current (NED),
``current_estimates`` (n, 3) per vessel, ``headings`` (n,) rad, ``holding`` whether the end
rule holds, plus the ground missions' entries.

Reward: ``-(|e_o| / 5 + |e_b| / 10 + 0.5 |e_f| / 30) - contact_penalty * new contacts``.
Success: the trajectory is over, |e_b| < 10 m and |e_f| < 20 m.
Version history: v0, initial release (the NSB on the measured vessels); v1 (issue 23), the
reference fleet tracked by line of sight, the station-keeping hold, 2000 s episodes (each id's
kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...controllers import Barycenter, RigidFormation
from ..core.scenario import Scenario, Layout
from ..core.scenario import batch_norm_sum as batch_norm
from ..core.config import GroundConfig
from ..core.fields import boolean, choice, point, positive, real
from ..core.supervisor import ObstacleLevels

__all__ = ["VesselFleetConfig", "VesselFleetScenario", "v_offsets", "FJORD_SEGMENTS",
           "FJORD_POINTS", "FIELD_POINTS", "minimum_jerk"]

#: scenario A: the two coasts of the bottleneck, (a, b) m in NED (320 m apart at the narrows)
FJORD_SEGMENTS = (((250.0, -500.0), (380.0, -160.0)), ((380.0, -160.0), (470.0, -160.0)),
                  ((470.0, -160.0), (600.0, -500.0)),
                  ((250.0, 500.0), (380.0, 160.0)), ((380.0, 160.0), (470.0, 160.0)),
                  ((470.0, 160.0), (600.0, 500.0)))
#: scenario A: the small obstacle after the bottleneck
FJORD_POINTS = ((660.0, -40.0),)
#: scenario B: the field of point obstacles
FIELD_POINTS = ((200.0, -120.0), (220.0, 90.0), (330.0, -10.0), (420.0, -170.0),
                (430.0, 140.0), (540.0, 40.0), (560.0, -130.0), (650.0, 160.0))


def v_offsets(n: int, spacing: float, half_angle: float) -> np.ndarray:
    """Offsets (n, 2) m from the barycenter of a V heading North (+x): vessel 0 at the apex, the
    others alternately on the port (-y) and starboard (+y) arm, ``spacing`` m apart along each
    arm, the arms ``half_angle`` rad from the backward axis."""
    k = np.arange(n)
    rank = (k + 1) // 2  # 0 apex, then 1, 1, 2, 2, ...
    side = np.where(k % 2 == 1, -1.0, 1.0)
    side[0] = 0.0
    off = np.stack([-rank * spacing * np.cos(half_angle),
                    side * rank * spacing * np.sin(half_angle)], axis=1)
    return off - off.mean(axis=0)


def minimum_jerk(t, t_end: float, start, goal):
    """The fifth-order polynomial s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / t_end clipped
    to [0, 1], from ``start`` to ``goal`` (2,) m: positions and velocities (B, 2) at times ``t``
    (B,) (zero velocity and acceleration at both ends, 5.1.5)."""
    tau = np.clip(np.asarray(t, float) / t_end, 0.0, 1.0)[:, None]
    s = tau ** 3 * (10.0 - 15.0 * tau + 6.0 * tau ** 2)
    ds = 30.0 * tau ** 2 * (1.0 - tau) ** 2 / t_end
    d = np.asarray(goal, float) - np.asarray(start, float)
    return np.asarray(start, float) + s * d, ds * d


@dataclass(frozen=True)
class VesselFleetConfig(GroundConfig):
    """Vessel fleet parameters (thesis defaults where it gives them; m, s, rad, N)."""

    VARIANTS = ("fjord", "obstacle_field", "hard", "open_water")
    RULES = dict(safe_distance=positive(), gain_obstacle=positive(), gain_barycenter=positive(),
                 gain_formation=positive(), start=point(), goal=point(),
                 trajectory_time=positive(), v_spacing=positive(), v_half_angle=positive(),
                 start_noise=real(0.0), end_hold=boolean(), hold_barycenter=positive(),
                 hold_formation=positive(), success_barycenter=positive(),
                 success_formation=positive(),
                 obstacle_rule=choice("closest", "statics_first", "vessels_first", "weighted"),
                 vessel_weight=positive(), expert=choice("direct", "reference"),
                 reference_speed=positive(), reference_method=choice("nsb", "layered",
                                                                     "motor_schema"),
                 los_lookahead=positive(), along_track_gain=real(0.0), station_gain=real(0.0),
                 station_speed=real(0.0))
    n_robots: int = 7
    duration: float = 1200.0
    dt: float = 1.0  # s, the NSB supervisor's period
    n_substeps: int = 10  # model integration (RK4) and maneuvering-controller steps per period
    arena: tuple = (-300.0, -650.0, 1200.0, 650.0)
    robot_radius: float = 15.0  # m, the hull's contact circle
    max_speed: float = 3.0  # m/s, the velocity reference at action 1
    drive: str = "vessel"
    n_obstacles: int = 2
    contact_penalty: float = 1.0
    safe_distance: float = 60.0  # m, from obstacles and from the other vessels
    gain_obstacle: float = 0.1
    obstacle_levels: int = 1
    braking: bool = False
    activation_range: float | None = None  # active only under the safe distance
    obstacle_activation_range: float | None = None
    gain_barycenter: float = 0.1
    gain_formation: float = 0.1
    start: tuple = (0.0, 0.0)  # m, the barycenter's start
    goal: tuple = (800.0, 0.0)  # m, the barycenter's goal
    trajectory_time: float = 700.0  # s
    v_spacing: float = 90.0  # m, between consecutive vessels along an arm
    v_half_angle: float = float(np.deg2rad(40.0))  # rad, arm to the backward axis
    start_noise: float = 5.0  # m, std of the random start perturbation
    end_hold: bool = True
    hold_barycenter: float = 15.0  # m, the end rule starts below these errors
    hold_formation: float = 30.0  # m
    success_barycenter: float = 10.0  # m
    success_formation: float = 20.0  # m
    # the vessel (nsb_gym.envs.core.embodiment.Vessel; its RULES check these)
    vessel_model: str = "linear"  # "linear" (the thesis' N) or "nonlinear" (Coriolis, D = N)
    actuation: str = "auto"  # the maneuvering controller's alpha2: "auto", "full" or "under"
    action: str = "velocity"  # "velocity" (NSB reference) or "force" (tau to the agent)
    current: tuple = (-1.0e4, -3.0e4, 0.0)  # N (NED), the thesis' current
    current_variation: float = 0.0  # relative amplitude of the current's slow variation
    current_period: float = 600.0  # s
    actuator_lag: float = 0.0  # s, first-order lag of the applied forces
    maneuver_period: float | None = None  # s, maneuvering-controller period; None: every sub-step
    heading_gain: float = 1.0e8  # k1 of (5.3), N m / rad
    velocity_gains: tuple = (1.05e6, 1.4e6, 3.3e8)  # K2 of (5.6): 0.3 /s x diag M
    adaptation_gains: tuple = (2.0e5, 2.0e5, 2.0e7)  # Gamma of (5.7)
    reference_filter: float = 5.0  # s, time constant of the reference low-pass filters
    turn_slowdown: bool = True  # surge reference cut to its component along the heading (ours)
    astern: bool = False  # a slow vessel whose course is far behind goes astern (ours)
    slowdown_power: float = 1.0  # turn_slowdown's factor: cos(course - heading) ** power
    hold_station: bool = False  # the hold keeps the velocity reference (station keeping, ours)
    # "closest" (the thesis' closest first, with obstacle_levels), or one level for the
    # environment's obstacles and one for the other vessels: "statics_first", "vessels_first";
    # "weighted": one level, another vessel taken before an obstacle unless it is more than
    # 1 / vessel_weight times farther (the thesis' 0.3 of 5.1.5, one reading)
    obstacle_rule: str = "closest"
    vessel_weight: float = 0.3
    # the expert: "direct" (the NSB on the measured vessels, v0) or "reference" (the NSB on a
    # reference fleet of material points, each vessel tracking its point by line of sight;
    # VesselFleet-v1, ours)
    expert: str = "direct"
    reference_speed: float = 1.0  # m/s, the reference points' speed cap
    reference_method: str = "nsb"  # the composition that moves the reference fleet
    los_lookahead: float = 60.0  # m, the line-of-sight lookahead of each vessel's tracking
    along_track_gain: float = 0.02  # 1/s, speed added per m behind the reference point
    station_gain: float = 0.02  # 1/s, the held vessels' velocity per m from their slot
    station_speed: float = 0.3  # m/s, at most (hold_station)


#: the "hard" realism of a vessel: GPS noise, a varying current, actuator lag (the ground
#: missions' REALISM_HARD is replaced: no wheels, no Bluetooth link)
VESSEL_HARD = dict(drive="vessel", wheel_quantization=False, position_noise=2.0,
                   heading_noise=float(np.deg2rad(1.0)), command_period=None, packet_loss=0.0,
                   command_delay=0, current_variation=0.3, current_period=600.0,
                   actuator_lag=2.0)


class VesselFleetScenario(Scenario):
    """Vessel fleet hooks on a batch of B environments (see the module docstring)."""

    name = "vessel_fleet"
    config_cls = VesselFleetConfig
    variant_defaults = {"fjord": {}, "obstacle_field": {}, "hard": VESSEL_HARD,
                        "open_water": {"start_noise": 0.0}}
    n_features = 4
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (("barycenter_error", 2), ("formation_error", 2))
    reward_weights = {"obstacle": 1.0, "barycenter": 1.0, "formation": 0.5}
    error_scales = {"obstacle": 5.0, "barycenter": 10.0, "formation": 30.0}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        field, open_water = cfg.variant == "obstacle_field", cfg.variant == "open_water"
        self._points = np.zeros((0, 2)) if open_water else \
            np.asarray(FIELD_POINTS if field else FJORD_POINTS, float)
        self._segments = np.zeros((0, 2, 2)) if field or open_water else \
            np.asarray(FJORD_SEGMENTS, float)
        weight = cfg.vessel_weight if cfg.obstacle_rule == "weighted" else 1.0
        self.levels = ObstacleLevels(cfg, points=self._points, segments=self._segments,
                                     robot_weight=weight)
        split = cfg.obstacle_rule in ("statics_first", "vessels_first")
        self._obstacle_rows = self._split_levels() if split else None
        self.barycenter = Barycenter(gain=cfg.gain_barycenter)
        self.formation = RigidFormation(gain=cfg.gain_formation)
        self.v = v_offsets(cfg.n_robots, cfg.v_spacing, cfg.v_half_angle)
        self.holding = np.zeros(self.n_envs, dtype=bool)
        # the reference fleet (expert="reference"): material points, their velocities, and the
        # envs whose points start at the vessels at the next events()
        B, n = self.n_envs, cfg.n_robots
        self.ref_positions = np.zeros((B, n, 2))
        self.ref_velocities = np.zeros((B, n, 2))
        self._ref_fresh = np.ones(B, dtype=bool)

    def _split_levels(self):
        """Two obstacle levels, one for the environment's obstacles and one for the other vessels,
        in the order ``obstacle_rule`` names (see the config)."""
        from ...controllers import ObstacleAvoidance

        cfg = self.cfg
        common = dict(safe_distance=cfg.safe_distance, gain=cfg.gain_obstacle)
        statics = ObstacleAvoidance(self._points, self._segments, avoid_robots=False, **common)
        vessels = ObstacleAvoidance(None, None, avoid_robots=True, **common)
        pair = [statics, vessels] if cfg.obstacle_rule == "statics_first" else [vessels, statics]
        return [(t, None) for t in pair]

    def layout(self):
        """The arena, the point obstacles (radius 10 m) and the coasts (radius 2 m)."""
        return Layout(self.arena(), points=self._points, point_radius=10.0,
                      segments=self._segments, segment_radius=2.0)

    def initial_state(self, rng):
        """The V around ``start`` heading North, perturbed by ``start_noise`` m; headings North
        with a 2 deg perturbation."""
        cfg = self.cfg
        p = np.asarray(cfg.start, float) + self.v + rng.normal(0.0, cfg.start_noise, self.v.shape)
        return p, rng.normal(0.0, np.deg2rad(2.0), cfg.n_robots), None

    def reset(self, envs):
        """Not holding; the reference points start at the vessels."""
        self.holding[envs] = False
        self._ref_fresh[envs] = True

    def reference(self, t):
        """The barycenter's reference position and velocity (B, 2) at the envs' times ``t``."""
        cfg = self.cfg
        return minimum_jerk(t, cfg.trajectory_time, cfg.start, cfg.goal)

    def stack(self, snap):
        """Obstacles, barycenter (with its reference velocity fed forward), V formation."""
        B = snap.positions.shape[0]
        pb, vb = self.reference(snap.time)
        rows = self.levels.rows() if self._obstacle_rows is None else self._obstacle_rows
        return rows + [
            (self.barycenter, pb, vb),
            (self.formation, np.broadcast_to(self.v.reshape(-1), (B, self.v.size)))]

    def _e(self, snap):
        return self.per_snapshot(snap, self._errors_of)

    def _errors_of(self, snap):
        p, a = snap.positions, snap.alive
        cnt = np.maximum(a.sum(axis=1), 1)[:, None]
        mean = np.where(a[..., None], p, 0.0).sum(axis=1) / cnt
        ef = self.v - (p - mean[:, None, :])
        pb, _ = self.reference(snap.time)
        return pb - mean, np.where(a[..., None], ef, 0.0)

    def errors(self, snap):
        """Obstacle violation, |e_b| and |e_f| (B,) m."""
        eb, ef = self._e(snap)
        return {"obstacle": self.obstacle_violation(snap), "barycenter": batch_norm(eb),
                "formation": batch_norm(ef)}

    def agent_features(self, snap):
        """(B, n, 4): the shared barycenter error and each vessel's formation error."""
        eb, ef = self._e(snap)
        return self.pack_features(snap, eb[:, None, :], ef)

    # the reference fleet (expert="reference") ----------------------------------------------
    def _advance_references(self, sim, envs):
        """One period of the reference fleet in the envs ``envs``: the points of fresh envs start
        at the vessels (at rest); the others move with ``reference_method``'s composition of
        the stack at the points (capped at ``reference_speed``)."""
        cfg = self.cfg
        fresh = envs & self._ref_fresh
        if fresh.any():
            self.ref_positions[fresh] = sim.true_positions[fresh]
            self.ref_velocities[fresh] = 0.0
            self._ref_fresh[fresh] = False
        step = envs & ~fresh
        if not step.any():
            return
        from ...controllers import combine
        from ..core.sim import Snapshot

        r, alive = self.ref_positions, sim.snap.alive
        rs = Snapshot(sim.time, r, np.zeros(alive.shape), self.ref_velocities, alive, None, None)
        v = np.asarray(combine(r, self.stack(rs), cfg.reference_method, alive=alive), float)
        speed = np.sqrt(np.einsum("...j,...j->...", v, v))
        v = v * np.minimum(1.0, cfg.reference_speed / np.maximum(speed, 1e-12))[..., None]
        self.ref_velocities[step] = v[step]
        self.ref_positions[step] = r[step] + cfg.dt * v[step]

    def _line_of_sight(self, p):
        """Each vessel's planar velocity (B, n, 2) m/s to track its reference point from ``p``:
        the course of the reference's velocity turned toward its path by atan(e_ct / lookahead)
        (e_ct the cross-track error), the speed the reference's plus ``along_track_gain`` times
        the along-track error; toward the point itself while it is at rest."""
        cfg = self.cfg
        rv = self.ref_velocities
        e = self.ref_positions - p
        ur = np.sqrt(np.einsum("...j,...j->...", rv, rv))
        en = np.sqrt(np.einsum("...j,...j->...", e, e))
        moving = ur > 0.05
        t = np.where(moving[..., None], rv / np.maximum(ur, 1e-12)[..., None],
                     e / np.maximum(en, 1e-12)[..., None])
        e_at = e[..., 0] * t[..., 0] + e[..., 1] * t[..., 1]
        e_ct = t[..., 0] * e[..., 1] - t[..., 1] * e[..., 0]
        chi = np.arctan2(t[..., 1], t[..., 0]) + np.arctan2(e_ct, cfg.los_lookahead)
        u = np.clip(ur + cfg.along_track_gain * e_at, 0.0, cfg.max_speed)
        return u[..., None] * np.stack([np.cos(chi), np.sin(chi)], axis=-1)

    def _station(self, p):
        """The held vessels' station keeping (hold_station): toward their final slots,
        ``station_gain`` per m, at most ``station_speed``."""
        cfg = self.cfg
        e = np.asarray(cfg.goal, float) + self.v - p
        en = np.sqrt(np.einsum("...j,...j->...", e, e))
        k = np.minimum(cfg.station_gain, cfg.station_speed / np.maximum(en, 1e-12))
        return k[..., None] * e

    def expert(self, snap, method):
        """With ``expert="reference"``: each vessel's line-of-sight tracking of its reference
        point (the held ones: their station keeping with ``hold_station``, else 0); otherwise
        None (the composition of the stack at the measured vessels)."""
        cfg = self.cfg
        if cfg.expert != "reference":
            return None
        if method != cfg.reference_method:
            raise ValueError(f"method: the reference fleet moves with reference_method="
                             f"{cfg.reference_method!r}; build the env with "
                             f"reference_method={method!r} for that expert")
        p = snap.positions
        v = self._line_of_sight(p)
        held = self.holding[:, None, None]
        if held.any():
            v = np.where(held, self._station(p) if cfg.hold_station else 0.0, v)
        return v

    def closest_approach(self, sim) -> np.ndarray:
        """(B,) the least distance m from any vessel's reference point (the vessels themselves
        with ``expert="direct"``) to an obstacle's boundary or to another vessel's point: the
        thesis' measure, the obstacle task's distance."""
        from ...controllers.search import KIND_POINT, closest_obstacles_batch

        cfg, lay = self.cfg, sim.layout
        p = self.ref_positions if cfg.expert == "reference" else sim.true_positions
        alive = sim.true_snap.alive
        best = np.full(p.shape[0], np.inf)
        if lay.points.shape[0] or lay.segments.shape[0]:
            c = closest_obstacles_batch(p, alive, points=lay.points, segments=lay.segments,
                                        avoid_robots=False)
            d = c.dist - np.where(c.kind == KIND_POINT, lay.point_radius, lay.segment_radius)
            best = np.minimum(best, np.where(alive, d, np.inf).min(axis=1))
        if p.shape[1] > 1:
            diff = p[:, :, None, :] - p[:, None, :, :]
            d2 = np.einsum("bijk,bijk->bij", diff, diff)
            d2[:, np.arange(p.shape[1]), np.arange(p.shape[1])] = np.inf
            d2[~(alive[:, :, None] & alive[:, None, :])] = np.inf
            best = np.minimum(best, np.sqrt(d2.min(axis=(1, 2))))
        return best

    def events(self, sim, envs):
        """The reference fleet's period (``expert="reference"``), then the end-of-mission rule
        (5.1.5): hold once the trajectory is over and the fleet is near its final configuration
        (and for the rest of the episode)."""
        cfg = self.cfg
        if cfg.expert == "reference":
            self._advance_references(sim, np.asarray(envs, dtype=bool))
        if not cfg.end_hold:
            return
        over = sim.time >= cfg.trajectory_time
        if not (envs & over).any():
            return
        eb, ef = self._errors_of(sim.true_snap)
        near = (batch_norm(eb) < cfg.hold_barycenter) & (batch_norm(ef) < cfg.hold_formation)
        start = envs & over & near & ~self.holding
        if start.any():
            self.holding |= start
            sim.embodiment.hold(np.broadcast_to(start[:, None], sim.alive.shape))

    def success(self, m):
        """(B,) the trajectory is over, |e_b| < 10 m and |e_f| < 20 m."""
        cfg = self.cfg
        return (m.time >= cfg.trajectory_time) & (m.errors["barycenter"] < cfg.success_barycenter) \
            & (m.errors["formation"] < cfg.success_formation)

    def info(self, sim):
        """``holding`` (B,) bool, whether the end-of-mission rule holds, the true ``headings``
        (B, n) rad (NED, from North toward East) and ``closest_approach`` (B,) m
        (:meth:`closest_approach`)."""
        return {"holding": self.holding.copy(), "headings": sim.true_headings.copy(),
                "closest_approach": self.closest_approach(sim)}

    #: the renderer draws North up, East to the right (NED)
    north_up = True

    def draw_extras(self, b):
        """The barycenter's goal, the final slots, the planned barycenter path and the hulls
        (40 m x 12 m outlines)."""
        cfg = self.cfg
        g = np.asarray(cfg.goal, float)
        t = np.linspace(0.0, cfg.trajectory_time, 30)
        path, _ = minimum_jerk(t, cfg.trajectory_time, cfg.start, cfg.goal)
        return {"target": g, "slots": g + self.v, "path": path, "hull": (40.0, 12.0),
                "legend": {"target": "barycenter goal", "slots": "final slot",
                           "path": "planned barycenter path", "robot": "vessel",
                           "arrow": "current estimate"}}

    def draw_state(self, sim, b):
        """The estimated current as an arrow from the fleet's barycenter (50 m per 1e4 N) and a
        time stamp."""
        w = sim.embodiment.ctrl.w_hat[b].mean(axis=0)
        p = sim.true_snap.positions[b][sim.true_snap.alive[b]]
        return {"arrow": (p.mean(axis=0), 50.0 * w[:2] / 1e4),
                "text": f"t = {sim.time[b]:.0f} s" + ("  holding" if self.holding[b] else "")}
