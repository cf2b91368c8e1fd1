r"""MANET: mobile antennas keep a multi-hop radio bridge between a robot and a base station (5.2).

Description
    A base station stands at [0, 0] m. A mobile robot (the thesis' *agent*) drives to its goals
    among obstacles; ``n_robots`` mobile antennas (holonomic points with a radio) arrange
    themselves so that the robot never loses its multi-hop link to the base (the bridge
    (5.15), ``c_0,n+1 c_n+1,0 != 0``). Embodiment: :class:`~nsb_gym.envs.core.embodiment.Antenna`
    (antennas 1.5 m/s, the robot 1 m/s; radio range 24 m, comfort zone 6-16 m, 5.2.5). T = 0.3 s.
    All NSB gains 0.5 (5.2.5).

Agents and slots
    The agents are the antennas (``antenna_0`` ...). The robot is the last robot slot: it
    follows its own NSB stack toward its scripted goals (a scripted slot of the core), or, with
    ``robot_agent=True``, it is an agent too (``robot``), with that stack as its expert.

Every step (5.2.3-5.2.4)
    1. The virtual chain re-forms from the measured positions
       (:func:`~nsb_gym.controllers.manet.virtual_chain`): from the base, the closest antenna
       in range, then the closest remaining one in its range...; if the chain cannot include
       every antenna, the previous chain stays (minus antennas that left); the robot links to its
       closest antenna. Ours, by default (``chain_search=4000``): before keeping the previous
       chain, a closest-first search with backtracking looks for an order that spans every
       antenna (the greedy path can dead-end while one exists). ``chain_search=0`` is the
       thesis' rule; it leaves a folded chain (a tail of antennas behind the robot's antenna)
       in place more often, and the robot then waits at the end of the stretched spine (goal
       reached in 12/16 seeds of scenario A against 15/16, ``benchmarks/fidelity_manet.py``).
    2. The priorities follow (one team stack; owned rows act on their own robot only, so each
       robot gets what its own stack gives, see :func:`~nsb_gym.controllers.manet.priority_links`):

       * every node: obstacle avoidance (walls and obstacles 10 m, the thesis' robot margin,
         kept by the antennas too; 4 m between any two robots; 4 m from the base);
       * an antenna ``k_j``: keep the previous node ``k_j-1`` (the base for ``k_1``) in its
         comfort zone, then keep the next one ``k_j+1``; the antenna closest to the robot also
         keeps the robot, between the two (``priority_order="anchored"``, the default); with
         ``priority_order="thesis"`` the printed order of 5.2.3: keep the robot, keep the
         next, keep the previous;
       * the robot: stay in its closest antenna's comfort zone (the row is off inside it, so
         this is the thesis' switch "near the comfort limit": the robot stops and waits), then
         its goal (:class:`~nsb_gym.controllers.MoveToGoal`, gain 0.5).

    Why "anchored" is our default (a deviation, measured in ``tests/test_manet.py`` and
    ``benchmarks/fidelity_manet.py``): 5.2.4 argues the chain never breaks because a velocity
    that leaves the previous antenna's comfort zone is projected into the null space of that
    connection task, which needs it *above* the pulls. With the printed order nothing holds
    ``k_1`` to the base once the robot pulls. The pull rows (keep the next antenna, keep the
    robot) act beyond ``pull_distance`` (12 m, ours) instead of d_max: with one d_max on every
    row the pulled node is held at exactly d_max, the pull error is 0 and the chain never
    follows (``pull_distance=None`` is that literal rule).

Scenarios (``variant``)
    ``"obstacles"`` (default, scenario A, Fig. 5.15): 7 antennas uniform in a 50 m square around
    the base (redrawn until the chain is formed and the robot connected), the robot at [10, 10]
    m, two line obstacles, the goal [0, 110] m (the thesis: reached in about 120 s).
    ``"building"`` (scenario B, Fig. 5.16): 10 antennas, a building of three rooms joined by
    doors, goals through via-points. The thesis prints neither layout; ours are
    :data:`OBSTACLE_WALLS`, :data:`BUILDING_WALLS` and :data:`BUILDING_ROUTE`.
    ``"hard"``: scenario A with a lossy radio: every link within range drops in a step with
    probability ``link_loss (d / r_max)^2`` with ``link_loss = 0.1`` (4 % for a 16 m link;
    drawn per link and step from the env's generator), 0.3 m position noise and 5 % lost
    command packets.

Antenna failure (``fail_antenna``, ``fail_time``, ``fail_mode``): at ``fail_time`` s antenna
``fail_antenna`` fails: ``"stop"`` (its motors: it stays where it is, its radio relays) or
``"leave"`` (it is gone; the chain re-forms without it where it can).

Info (per env): ``connected`` the bridge (5.15) this step (with the lossy radio: over the links
that are up), ``connected_range`` the bridge of the range graph alone, ``hops`` the base -> robot
hop count (-1: none), ``chain`` (n,) the chain order (antenna indices, -1 padding),
``chain_complete`` whether the chain spans every antenna in the arena, ``robot_antenna`` the
robot's closest antenna, ``waypoint`` the index of the robot's current goal, ``success`` once
the robot has reached its last goal. ``robot_position`` and ``base_position`` on the env.

Agent features (8): offsets (m) to the antenna's previous node, next node and the robot,
whether it is the robot's antenna, its chain position / n (for the robot: its antenna, its
current goal, 0, 0, 1).

Task errors: ``obstacle`` (the largest intrusion into a safe distance, m), ``connection`` (the
largest excess of a chain link or the robot's link over its d_max, m), ``goal`` (the robot's
remaining route length, m).

Reward: ``-(e_o + e_c + e_g / 100) - 10 (not connected) - contact_penalty * new contacts``.
Success: the robot has reached its last goal (within ``goal_tolerance``).
Version history: v0, initial release; v1 (issue 24), solid contacts and the stall supervisor
(a 10 s window and escape) (each id's kwargs: the mission's docs page, CHANGELOG.md).
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np

from ...controllers import MoveToGoal, ObstacleAvoidance
from ...controllers.manet import (
    BASE,
    NONE,
    ORDERS,
    ChainConnection,
    bridge,
    link_graph,
    link_limits,
    virtual_chain,
)
from ..core.scenario import Layout, Scenario, offset_bounds
from ..core.config import GroundConfig
from ..core.embodiment import antenna_radio
from ..core.fields import (
    boolean,
    choice,
    nonempty_tuple,
    optional,
    point,
    positive,
    real,
    rule,
)
from ..core.supervisor import ObstacleLevels

__all__ = ["ManetConfig", "ManetScenario", "OBSTACLE_WALLS", "BUILDING_WALLS", "BUILDING_ROUTE",
           "team_links"]

#: scenario A: the two line obstacles (ours; the thesis prints no coordinates), m
OBSTACLE_WALLS = (((3.0, 40.0), (45.0, 40.0)), ((-45.0, 75.0), (-1.0, 75.0)))
#: scenario A's goal
OBSTACLE_ROUTE = ((0.0, 110.0),)

#: scenario B: a building (outer walls and the walls between three rooms, doors 40 m wide: with
#: the 10 m margin from walls, 20 m of each door is passable), m
BUILDING_WALLS = (
    # outer walls
    ((-40.0, -40.0), (125.0, -40.0)), ((125.0, -40.0), (125.0, 125.0)),
    ((125.0, 125.0), (-40.0, 125.0)), ((-40.0, 125.0), (-40.0, -40.0)),
    # the hall (south) and the two rooms (north): a wall at y = 40 with a door x in [5, 45]
    ((-40.0, 40.0), (5.0, 40.0)), ((45.0, 40.0), (125.0, 40.0)),
    # the rooms, split at x = 60, with a door y in [85, 125] at the north end
    ((60.0, 40.0), (60.0, 85.0)),
)
#: scenario B: the robot's via-points and goals, in order (the last one is the mission's goal)
BUILDING_ROUTE = ((25.0, 40.0), (20.0, 70.0), (40.0, 100.0), (80.0, 100.0), (90.0, 65.0))


#: most pairs closer than ``safe_distance`` a uniform start draw may have on average: beyond,
#: the 10,000 draws of :meth:`ManetScenario.initial_state` all fail (P ~ exp(-13.8) = 1e-6 each)
START_CLOSE_PAIRS_MAX = 13.8


def start_close_pairs(m: int, s: float, box: float) -> float:
    """Mean number of pairs closer than ``s`` among ``m`` antennas uniform in a ``box`` square
    plus the base and the robot: ``C(m + 2, 2) p`` with ``p = pi r^2 - 8/3 r^3 + r^4 / 2``
    (``r = s / box``) the probability that two uniform points of the square are closer than
    ``s``. ``exp(-mean)`` is (a little above) the chance that a draw has no such pair."""
    r = min(s / box, 1.0)
    p = math.pi * r ** 2 - 8.0 / 3.0 * r ** 3 + 0.5 * r ** 4
    return math.comb(int(m) + 2, 2) * p


@dataclass(frozen=True)
class ManetConfig(GroundConfig):
    """MANET parameters (thesis 5.2.5 where it gives them; m, s)."""

    VARIANTS = ("obstacles", "building", "hard")
    RULES = dict(safe_distance=positive(), obstacle_distance=positive(),
                 gain_obstacle=positive(), gain_connection=positive(), gain_goal=positive(),
                 base=point(), robot_start=point(), route=optional(nonempty_tuple(point())),
                 antenna_start=optional(nonempty_tuple(point())),
                 start_box=positive(), waypoint_tolerance=positive(),
                 goal_tolerance=positive(), priority_order=choice(*ORDERS),
                 pull_distance=optional(positive()), robot_agent=boolean(),
                 chain_search=rule("an integer >= 0", lambda v: isinstance(v, (int, np.integer))
                                   and not isinstance(v, bool) and v >= 0),
                 link_loss=real(0.0, 1.0), fail_antenna=optional(rule(
                     "an antenna index >= 0", lambda v: isinstance(v, (int, np.integer))
                     and not isinstance(v, bool) and v >= 0)),
                 fail_time=real(0.0), fail_mode=choice("stop", "leave"),
                 connection_penalty=real(0.0))
    n_robots: int = 7  # the antennas (the agents); the robot is one more slot
    duration: float = 240.0
    dt: float = 0.3  # s, T of 5.2.5
    n_substeps: int = 3
    arena: tuple = (-60.0, -40.0, 70.0, 140.0)
    robot_radius: float = 0.5  # m, contact radius of antennas and robot
    max_speed: float = 1.5  # m/s, the antennas
    drive: str = "antenna"
    n_neighbours: int = 3
    n_obstacles: int = 2
    contact_penalty: float = 1.0
    # the radio (the Antenna embodiment's fields, 5.11-5.12)
    robot_speed: float = 1.0  # m/s
    radio_range: float = 24.0  # m, r_max at power 1
    power: float = 1.0
    path_loss: float = 2.0  # exponent of the log-distance channel
    comfort_margin: float = 1.0 / 3.0  # Delta: d_max = (1 - Delta) r_max = 16 m
    d_min: float = 6.0  # m
    antenna_power: tuple | None = None  # one power level per antenna (None: ``power``)
    # tasks
    safe_distance: float = 4.0  # m, between any two robots, and from the base
    obstacle_distance: float = 10.0  # m, from walls and obstacles (5.2.5)
    gain_obstacle: float = 0.5
    gain_connection: float = 0.5
    gain_goal: float = 0.5
    priority_order: str = "anchored"  # or "thesis" (5.2.3 as printed)
    pull_distance: float | None = 12.0  # m, d_max of the pull rows; None: the link's d_max
    chain_search: int = 4000  # node expansions of the chain search when greedy fails; 0: thesis
    # the mission
    base: tuple = (0.0, 0.0)
    robot_start: tuple = (10.0, 10.0)
    route: tuple | None = None  # the robot's via-points and goals; None: the variant's
    start_box: float = 50.0  # m, side of the square the antennas start in, around the base
    antenna_start: tuple | None = None  # the antennas' start positions; None: drawn (above)
    waypoint_tolerance: float = 3.0  # m, a via-point counts as passed
    goal_tolerance: float = 2.0  # m, the last goal counts as reached
    robot_agent: bool = False  # the robot is an agent too
    link_loss: float = 0.0  # drop probability of a link at r_max (the lossy radio)
    fail_antenna: int | None = None
    fail_time: float = 60.0  # s
    fail_mode: str = "stop"  # "stop" (motors) or "leave"
    connection_penalty: float = 10.0  # reward per step without the bridge

    def __post_init__(self):
        super().__post_init__()
        if self.drive != "antenna":
            raise ValueError(f"drive: MANET's nodes are antennas; expected 'antenna', got "
                             f"{self.drive!r}")
        if self.antenna_start is not None and len(self.antenna_start) != self.n_robots:
            raise ValueError(f"antenna_start: expected {self.n_robots} positions (one per "
                             f"antenna), got {len(self.antenna_start)}")
        if self.fail_antenna is not None and self.fail_antenna >= self.n_robots:
            raise ValueError(f"fail_antenna: antenna {self.fail_antenna} out of range for "
                             f"n_robots = {self.n_robots}")
        half = 0.5 * self.start_box
        a = self.arena
        b = self.base
        if not (a[0] < b[0] - half and b[0] + half < a[2] and a[1] < b[1] - half
                and b[1] + half < a[3]):
            raise ValueError(f"start_box: the {self.start_box} m square around the base {b} "
                             f"must lie inside the arena {a}")
        if self.antenna_start is None:
            lam = start_close_pairs(self.n_robots, self.safe_distance, self.start_box)
            if lam > START_CLOSE_PAIRS_MAX:
                need = self.safe_distance * math.sqrt(
                    math.pi * math.comb(self.n_robots + 2, 2) / 4.0)
                raise ValueError(
                    f"n_robots: {self.n_robots} antennas cannot be drawn {self.safe_distance:g} m "
                    f"apart in a {self.start_box:g} m start_box (a uniform draw has "
                    f"{lam:.0f} pairs closer than that on average; the draws would fail); "
                    f"give the antennas' positions (antenna_start), or a start_box of at least "
                    f"{need:.0f} m (and an arena around it)")


#: scenario B's arena and antenna count; the hard variant's radio and links
MANET_BUILDING = dict(n_robots=10, duration=600.0, arena=(-45.0, -45.0, 130.0, 130.0))
MANET_HARD = dict(drive="antenna", wheel_quantization=False, position_noise=0.3,
                  heading_noise=0.0, command_period=None, packet_loss=0.05, command_delay=0,
                  link_loss=0.1)


def team_links(chain, closest, n_antennas: int, order: str = "anchored"):
    """The link tables and kinds of 5.2.3's per-robot stacks as three team levels, vectorized.

    The same tables as :func:`~nsb_gym.controllers.manet.priority_links` of
    :func:`~nsb_gym.controllers.manet.dynamic_priorities` (tested equal), without the per-env
    Python loop. Slots: antennas 0..m-1, the robot m.

    Args:
        chain: (B, m) chain order, NONE-padded; closest: (B,) the robot's antenna (NONE: none).
        n_antennas: m. order: "anchored" or "thesis".

    Returns:
        (links (3, B, m + 1, 2), kinds (3, B, m + 1) int: 0 none, 1 next, 2 previous, 3 keep the
        robot, 4 the robot's comfort).
    """
    B, m = chain.shape
    n = m + 1
    envs = np.arange(B)[:, None]
    valid = chain >= 0
    pos = np.full((B, m), -1)  # chain position of each antenna (-1: not in the chain)
    bi, ji = np.nonzero(valid)
    pos[bi, chain[bi, ji]] = ji
    inch = pos >= 0
    pc = np.maximum(pos, 0)
    prev = np.where(pc > 0, chain[envs, np.maximum(pc - 1, 0)], BASE)
    nxt_j = np.minimum(pc + 1, m - 1)
    nxt = np.where(pc + 1 < m, chain[envs, nxt_j], NONE)
    nxt = np.where(inch, nxt, NONE)
    has_next = nxt >= 0
    is_close = (np.arange(m)[None, :] == closest[:, None]) & inch
    L = np.full((3, B, n), -9, dtype=np.int64)  # the other end (-9: no row)
    K = np.zeros((3, B, n), dtype=np.int64)
    # per antenna: the ordered list of (kind, other) rows, filled level by level
    if order == "anchored":
        seq = [(2, prev, inch), (3, np.full((B, m), m), is_close), (1, nxt, has_next)]
    else:
        seq = [(3, np.full((B, m), m), is_close), (1, nxt, has_next), (2, prev, inch)]
    level = np.zeros((B, m), dtype=np.int64)
    ant_L = np.full((3, B, m), -9, dtype=np.int64)
    ant_K = np.zeros((3, B, m), dtype=np.int64)
    for kind, other, present in seq:
        for lv in range(3):
            put = present & (level == lv)
            ant_L[lv] = np.where(put, other, ant_L[lv])
            ant_K[lv] = np.where(put, kind, ant_K[lv])
        level = level + present
    L[:, :, :m], K[:, :, :m] = ant_L, ant_K
    has = closest >= 0
    L[0, :, m] = np.where(has, closest, -9)
    K[0, :, m] = np.where(has, 4, 0)
    heads = np.broadcast_to(np.arange(n), (3, B, n))
    row = K > 0
    links = np.stack([np.where(row, heads, NONE), np.where(row, L, NONE)], axis=-1)
    return links, K


class ManetScenario(Scenario):
    """MANET hooks on a batch of B environments (see the module docstring)."""

    name = "manet"
    config_cls = ManetConfig
    variant_defaults = {"obstacles": {}, "building": MANET_BUILDING, "hard": MANET_HARD}
    n_features = 8
    #: (name, width) of the features, in order (``obs_slices``)
    feature_names = (
        ("to_previous", 2), ("to_next", 2), ("to_robot", 2), ("is_robot_antenna", 1),
        ("chain_position", 1))
    reward_weights = {"obstacle": 1.0, "connection": 1.0, "goal": 1.0}
    error_scales = {"obstacle": 1.0, "connection": 1.0, "goal": 100.0}

    def __init__(self, cfg, n_envs=1):
        super().__init__(cfg, n_envs)
        self.m = m = int(cfg.n_robots)
        building = cfg.variant == "building"
        self._walls = np.asarray(BUILDING_WALLS if building else OBSTACLE_WALLS, float)
        route = cfg.route if cfg.route is not None else (
            BUILDING_ROUTE if building else OBSTACLE_ROUTE)
        self.route = np.asarray(route, float)
        self.base = np.asarray(cfg.base, float)
        self.levels = ObstacleLevels(cfg, safe_distance=cfg.obstacle_distance,
                                     segments=self._walls)
        self.base_task = ObstacleAvoidance(points=self.base[None], avoid_robots=False,
                                           safe_distance=cfg.safe_distance,
                                           gain=cfg.gain_obstacle)
        self.link_tasks = [ChainConnection(links=np.full((m + 1, 2), NONE), owned=True,
                                           base=self.base, gain=cfg.gain_connection)
                           for _ in range(3)]
        self.goal_task = MoveToGoal(gain=cfg.gain_goal)
        B = self.n_envs
        self.chain = np.full((B, m), NONE, dtype=np.int64)
        self.robot_antenna = np.full(B, NONE, dtype=np.int64)
        self.chain_complete = np.zeros(B, dtype=bool)
        self.waypoint = np.zeros(B, dtype=np.int64)
        self.reached = np.zeros(B, dtype=bool)
        self.connected = np.ones(B, dtype=bool)
        self.connected_range = np.ones(B, dtype=bool)
        self.hops = np.zeros(B, dtype=np.int64)
        self.failed = np.zeros(B, dtype=bool)
        self._tables = None
        #: (m + 1,) r_max and d_max of the antennas and the robot (the embodiment's radio)
        _, self._r_max, self._d_max = antenna_radio(cfg, m + 1)

    # slots --------------------------------------------------------------------------------
    @property
    def n_slots(self):
        """The antennas and the robot (the last slot)."""
        return self.m + 1

    @property
    def n_agents(self):
        """The antennas, and the robot with ``robot_agent``."""
        return self.m + 1 if self.cfg.robot_agent else self.m

    def agent_names(self):
        """``antenna_0`` ... and, with ``robot_agent``, ``robot``."""
        return [f"antenna_{i}" for i in range(self.m)] + (["robot"] if self.cfg.robot_agent else [])

    # hooks --------------------------------------------------------------------------------
    def layout(self):
        """The arena, the walls (radius 0.5 m) and the base station (a point of radius 1 m)."""
        return Layout(self.arena(), points=self.base[None], point_radius=1.0,
                      segments=self._walls, segment_radius=0.5)

    def _radio(self):
        """r_max of the nodes [base, antennas..., robot] (N,) m: the base's at power 1."""
        return np.concatenate([[float(self.cfg.radio_range)], self._r_max])

    def initial_state(self, rng):
        """``antenna_start`` if given; else antennas uniform in the ``start_box`` square around
        the base, redrawn until the virtual chain spans them all, the robot is in range of one, every two robots are
        ``safe_distance`` apart and every antenna is ``obstacle_distance`` from the walls."""
        from ...controllers.obstacle import segment_closest_points

        cfg = self.cfg
        m = self.m
        r_nodes = self._radio()
        robot = np.asarray(cfg.robot_start, float)
        if cfg.antenna_start is not None:  # given: used as they are (no draw)
            return np.vstack([np.asarray(cfg.antenna_start, float), robot]), np.zeros(m + 1), None
        for _ in range(10000):
            a = self.base + rng.uniform(-0.5 * cfg.start_box, 0.5 * cfg.start_box, (m, 2))
            p = np.vstack([a, robot])
            q = np.vstack([self.base, p])
            d = np.hypot(*(q[:, None, :] - q[None, :, :]).transpose(2, 0, 1))
            d[np.diag_indices_from(d)] = np.inf
            if d.min() < cfg.safe_distance:
                continue
            if self._walls.shape[0]:
                w = segment_closest_points(p, self._walls)
                if np.hypot(*(w - p[:, None, :]).transpose(2, 0, 1)).min() < cfg.obstacle_distance:
                    continue
            vc = virtual_chain(self.base, a, robot, r_nodes[:m + 1])
            if not vc.reformed:
                continue
            if not bridge(link_graph(q, r_nodes), 0, m + 1).connected:
                continue
            return p, np.zeros(m + 1), None
        raise ValueError(f"start_box: no start with a formed chain found in 10000 draws for "
                         f"{m} antennas {cfg.safe_distance} m apart in a {cfg.start_box} m square "
                         f"(every antenna must join one chain from the base to the robot; random "
                         f"draws rarely give one beyond about 25 antennas); give the antennas' "
                         f"positions (antenna_start), or change the start_box or the radio range")

    def reset(self, envs):
        """A fresh chain (formed greedily at the first events), the first goal."""
        self.chain[envs] = NONE
        self.robot_antenna[envs] = NONE
        self.waypoint[envs] = 0
        self.reached[envs] = False
        self.failed[envs] = False
        self.connected[envs] = True
        self.connected_range[envs] = True

    def events(self, sim, envs):
        """The antenna failure, the robot's goals, the virtual chain (from the measured
        snapshot) and the bridge (of the true positions, over the links that are up)."""
        cfg = self.cfg
        if cfg.fail_antenna is not None:
            due = envs & ~self.failed & (sim.time + 1e-9 >= cfg.fail_time)
            if due.any():
                self.failed |= due
                i = int(cfg.fail_antenna)
                if cfg.fail_mode == "leave":
                    for b in np.flatnonzero(due):
                        sim.remove_robot(b, i)
                    sim.refresh(due)
                else:
                    mask = np.zeros((self.n_envs, self.n_slots), dtype=bool)
                    mask[due, i] = True
                    sim.embodiment.freeze(mask)
        m = self.m
        tp = sim.true_snap.positions
        # the robot's goals
        wp = self.route[np.minimum(self.waypoint, len(self.route) - 1)]
        dist = np.hypot(*(tp[:, m] - wp).T)
        last = self.waypoint >= len(self.route) - 1
        passed = envs & ~last & (dist < cfg.waypoint_tolerance)
        self.waypoint[passed] += 1
        self.reached |= envs & last & (dist < cfg.goal_tolerance)
        # the virtual chain (5.2.4) from the measured snapshot
        snap = sim.snap
        alive = snap.alive[:, :m]
        prev = self._compact(self.chain, alive)
        r_nodes = self._radio()
        vc = virtual_chain(self.base, snap.positions[:, :m], snap.positions[:, m],
                           r_nodes[:m + 1], previous=prev, alive=alive, search=cfg.chain_search)
        self.chain[envs] = vc.chain[envs]
        self.chain_complete[envs] = vc.reformed[envs]
        self.robot_antenna[envs] = vc.agent_antenna[envs]
        self._tables = None
        # the bridge (5.15) on the true positions
        q = np.concatenate([np.broadcast_to(self.base, (self.n_envs, 1, 2)), tp], axis=1)
        al = np.concatenate([np.ones((self.n_envs, 1), bool), sim.true_snap.alive], axis=1)
        G = link_graph(q, r_nodes, alive=al)
        rng_ok = bridge(G, 0, m + 1)
        self.connected_range[envs] = rng_ok.connected[envs]
        if cfg.link_loss > 0:
            N = m + 2
            d = np.hypot(*(q[:, :, None, :] - q[:, None, :, :]).transpose(3, 0, 1, 2))
            prob = cfg.link_loss * np.minimum(d / r_nodes[None, :, None], 1.0) ** 2
            iu = np.triu_indices(N, 1)
            drop = np.zeros((self.n_envs, N, N), dtype=bool)
            for b in np.flatnonzero(envs):
                u = sim.rngs[b].random(len(iu[0]))
                drop[b][iu] = u < prob[b][iu]
            drop |= drop.transpose(0, 2, 1)
            G = G & ~drop
            lossy = bridge(G, 0, m + 1)
            self.connected[envs] = lossy.connected[envs]
            self.hops[envs] = lossy.hops_ij[envs]
        else:
            self.connected[envs] = rng_ok.connected[envs]
            self.hops[envs] = rng_ok.hops_ij[envs]

    @staticmethod
    def _compact(chain, alive):
        """The chain with the antennas no longer in the arena taken out (order kept)."""
        B, m = chain.shape
        valid = chain >= 0
        ok = valid & alive[np.arange(B)[:, None], np.maximum(chain, 0)]
        if (ok == valid).all():
            return chain
        key = np.where(ok, np.arange(m)[None, :], m + np.arange(m)[None, :])
        order = np.argsort(key, axis=1, kind="stable")
        out = np.take_along_axis(np.where(ok, chain, NONE), order, axis=1)
        return out

    def _link_tables(self):
        """The three team link levels with their limits (d_min, d_max per slot)."""
        if self._tables is None:
            cfg = self.cfg
            links, kinds = team_links(self.chain, self.robot_antenna, self.m, cfg.priority_order)
            emb_lo = np.full(self.n_slots, float(cfg.d_min))
            tables = []
            for lv in range(3):
                lo, hi = link_limits(links[lv], emb_lo, self._d_max, base_d_min=cfg.d_min,
                                     base_d_max=self._base_d_max)
                if cfg.pull_distance is not None:
                    pull = (kinds[lv] == 1) | (kinds[lv] == 3)
                    hi = np.where(pull, np.minimum(hi, cfg.pull_distance), hi)
                    hi = np.maximum(hi, lo + 1e-6)
                tables.append((links[lv], lo, hi))
            self._tables = tables
        return self._tables

    @property
    def _base_d_max(self):
        return (1.0 - float(self.cfg.comfort_margin)) * float(self.cfg.radio_range)

    def stack(self, snap):
        """Obstacles, the base, the three link levels, the robot's goal."""
        rows = self.levels.rows() + [(self.base_task, None)]
        for task, (links, lo, hi) in zip(self.link_tasks, self._link_tables(), strict=True):
            task.links = links
            task.set_limits(lo, hi)
            rows.append((task, None))
        goal = snap.positions.copy()
        goal[:, self.m] = self._waypoints()
        stall = self.levels.stall
        if stall is not None and stall.escaping:  # the escape of a folded chain: its tail
            tail = self._tail() & stall.active[:, None]  # moves to the robot
            goal[:, :self.m] = np.where(tail[..., None], snap.positions[:, self.m:self.m + 1],
                                        goal[:, :self.m])
        rows.append((self.goal_task, goal.reshape(goal.shape[0], -1)))
        return rows

    def _tail(self):
        """(B, m) bool: the antennas after the robot's antenna in the chain (a folded chain's
        tail, which no link to the robot uses)."""
        B, m = self.chain.shape
        at = (self.chain == self.robot_antenna[:, None]) & (self.chain >= 0)
        k = np.where(at.any(axis=1), at.argmax(axis=1), m)
        after = (np.arange(m)[None, :] > k[:, None]) & (self.chain >= 0)
        tail = np.zeros((B, m), bool)
        envs = np.broadcast_to(np.arange(B)[:, None], (B, m))
        tail[envs[after], self.chain[after]] = True
        return tail

    def _waypoints(self):
        return self.route[np.minimum(self.waypoint, len(self.route) - 1)]

    def _route_left(self, p_robot):
        """(B,) the robot's remaining route length m: to its current goal, then along the
        route."""
        seg = np.r_[np.hypot(*np.diff(self.route, axis=0).T), 0.0] if len(self.route) > 1 \
            else np.zeros(1)
        tail = np.cumsum(seg[::-1])[::-1]  # length from goal k to the last goal
        k = np.minimum(self.waypoint, len(self.route) - 1)
        return np.hypot(*(p_robot - self.route[k]).T) + tail[k]

    def errors(self, snap):
        """Obstacle violation, the worst link excess over d_max, the robot's route left (B,)
        m."""
        return self.per_snapshot(snap, self._errors_of)

    def _errors_of(self, snap):
        p = snap.positions
        m = self.m
        B = p.shape[0]
        envs = np.arange(B)[:, None]
        c = self.chain
        valid = c >= 0
        cc = np.maximum(c, 0)
        prev = np.concatenate([np.broadcast_to(self.base, (B, 1, 2)), p[envs, cc[:, :-1]]], axis=1)
        d = np.hypot(*(p[envs, cc] - prev).transpose(2, 0, 1))
        dmax = np.minimum(self._d_max[cc], np.concatenate(
            [np.full((B, 1), self._base_d_max), self._d_max[cc[:, :-1]]], axis=1))
        ex = np.where(valid, d - dmax, 0.0).max(axis=1, initial=0.0)
        ra = self.robot_antenna
        has = ra >= 0
        dr = np.hypot(*(p[:, m] - p[np.arange(B), np.maximum(ra, 0)]).T)
        ex = np.maximum(ex, np.where(has, dr - np.minimum(self._d_max[m],
                                                          self._d_max[np.maximum(ra, 0)]), 0.0))
        return {"obstacle": self.obstacle_violation(snap),
                "connection": np.maximum(ex, 0.0),
                "goal": self._route_left(p[:, m])}

    def feature_bounds(self, box):
        """An antenna's features: the previous node (an antenna or the base) and the next
        antenna (or itself) less its position, the robot less it, each within the box (and the
        base); the flag and the chain position in [0, 1]."""
        lo, hi = super().feature_bounds(box)
        lo[6:8], hi[6:8] = 0.0, 1.0
        if box is None:
            return lo, hi
        b = self.base
        lo[0:2], hi[0:2] = offset_bounds(np.minimum(box[:2], b), np.maximum(box[2:], b), box)
        lo[2:4], hi[2:4] = offset_bounds(box[:2], box[2:], box)
        lo[4:6], hi[4:6] = offset_bounds(box[:2], box[2:], box)
        return lo, hi

    def agent_features(self, snap):
        """(B, n + 1, 8), see the module docstring."""
        p = snap.positions
        B = p.shape[0]
        m = self.m
        envs = np.arange(B)
        out = np.zeros((B, m + 1, 8))
        c = self.chain
        valid = c >= 0
        bi, ji = np.nonzero(valid)
        a = c[bi, ji]
        prev = np.where((ji > 0)[:, None], p[bi, c[bi, np.maximum(ji - 1, 0)]], self.base)
        has_next = (ji + 1 < m)
        nj = np.minimum(ji + 1, m - 1)
        nxt_i = c[bi, nj]
        has_next &= nxt_i >= 0
        nxt = np.where(has_next[:, None], p[bi, np.maximum(nxt_i, 0)], p[bi, a])
        out[bi, a, 0:2] = prev - p[bi, a]
        out[bi, a, 2:4] = nxt - p[bi, a]
        out[bi, a, 7] = (ji + 1) / m
        out[:, :m, 4:6] = p[:, m:m + 1] - p[:, :m]
        ra = self.robot_antenna
        has = ra >= 0
        out[envs[has], ra[has], 6] = 1.0
        out[:, m, 0:2] = np.where(has[:, None], p[envs, np.maximum(ra, 0)] - p[:, m], 0.0)
        out[:, m, 2:4] = self._waypoints() - p[:, m]
        out[:, m, 7] = 1.0
        return np.where(snap.alive[..., None], out, 0.0)

    def reward(self, m):
        """The default shaping minus ``connection_penalty`` per step without the bridge."""
        return super().reward(m) - self.cfg.connection_penalty * (~self.connected)

    def success(self, m):
        """(B,) the robot has reached its last goal."""
        return self.reached.copy()

    @property
    def safety_radius(self):
        """The robots' safe distance m."""
        return float(self.cfg.safe_distance)

    def info(self, sim):
        """``connected``, ``connected_range``, ``hops``, ``chain``, ``chain_complete``,
        ``robot_antenna``, ``waypoint`` (see the module docstring)."""
        return {"connected": self.connected.copy(), "connected_range": self.connected_range.copy(),
                "hops": self.hops.copy(), "chain": self.chain.copy(),
                "chain_complete": self.chain_complete.copy(),
                "robot_antenna": self.robot_antenna.copy(), "waypoint": self.waypoint.copy()}

    def robot_positions(self, sim):
        """(B, 2) the robot's true positions m."""
        return sim.true_positions[:, self.m].copy()

    def draw_extras(self, b):
        """The route's goals, the base station; no barycenter."""
        return {"targets": self.route, "star": self.base, "barycenter": False,
                "legend": {"robot": "antenna", "target": "via-point / goal",
                           "circles": "comfort zone (d_max)", "links": "radio link",
                           "chain": "virtual chain", "marked": "robot",
                           "path": "robot's antenna"}}

    def draw_state(self, sim, b):
        """The comfort zones (d_max rings), the radio links in range, the virtual chain from the
        base to the robot, the robot (blue) and a time stamp."""
        m = self.m
        p = sim.true_snap.positions[b]
        al = sim.true_snap.alive[b]
        rings = [(p[i], self._d_max[i]) for i in range(m) if al[i]]
        q = np.vstack([self.base, p])
        ok = np.r_[True, al]
        r_nodes = self._radio()
        G = link_graph(q[None], r_nodes[None], alive=ok[None])[0]
        G = G & G.T
        links = [(q[i], q[j]) for i in range(m + 2) for j in range(i + 1, m + 2) if G[i, j]]
        c = [int(k) for k in self.chain[b] if k >= 0]
        chain = [self.base] + [p[k] for k in c]
        ra = int(self.robot_antenna[b])
        text = f"t = {sim.time[b]:.1f} s  hops {int(self.hops[b])}" + \
            ("" if self.connected[b] else "  NO BRIDGE")
        out = {"circles": rings, "links": links, "chain": np.asarray(chain), "marked": p[m:m + 1],
               "text": text}
        if ra >= 0:
            out["path"] = np.asarray([p[ra], p[m]])
        return out
