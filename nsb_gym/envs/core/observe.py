"""Per-agent observations, shared by every ground mission (fixed size, float32).

Layout of one agent's vector (``K = n_neighbours``, ``M = n_obstacles``, ``k`` mission features):

======================  =====  ======================================  ========================
entries                 unit   meaning                                 bounds (:func:`obs_bounds`)
======================  =====  ======================================  ========================
0-1                     m      own measured position x, y              arena + 0.19 m (1)
2-3                     -      cos, sin of own measured heading        [-1, 1]
4-5                     m/s    own velocity                            infinite (2)
6                       -      alive flag (1 in the arena, 0 lost:     [0, 1]
                               all other entries 0)
7 .. 7+k                task   the mission's task errors for this      the mission's (3)
                               agent (see the mission)
next 3K                 m, -   K nearest robots: relative x, y and a   differences of (1);
                               present flag, nearest first             flag [0, 1]
next 3M                 m, -   M nearest obstacles (points, closest    obstacles less (1), no
                               points of segments, ball): relative x,  ball (4); flag [0, 1]
                               y of the closest point, present flag
last 2 (option)         -      the agent's NSB expert action           [-1, 1]
last 2 k (option)       -      the agent's last k actions, newest      [-1, 1] (5)
                               first (``obs_history``)
======================  =====  ======================================  ========================

Bounds: every interval contains 0 (a lost robot's entries) and the metre bounds are widened by
1e-4 relative (at least 1e-4 m) for float32 rounding. (1) The arena widened to the walls' axes
(:data:`WALL_REACH`), when the walls hold (:func:`walls_hold`) and ``position_noise`` is 0;
otherwise infinite, as is everything derived from positions. (2) Contact impulses (and solid
contacts' held loads) carry a body past its drive's speed: no certain bound; the vessels' body
velocities likewise. (3) :meth:`~nsb_gym.envs.core.scenario.Scenario.feature_bounds`, infinite
by default. (4) Infinite when the layout has a ball (its speed, hence its position, has no
certain bound). (5) The actions as sent: in [-1, 1] for actions in the action space.
"""

from __future__ import annotations

import numpy as np

from ...controllers.obstacle import _DENSE_ROBOTS_MAX

__all__ = ["obs_size", "obs_slices", "obs_bounds", "position_box", "walls_hold",
           "build_observations_batch", "nearest_robots", "pair_sq_distances_batch",
           "kd_neighbours_batch", "WALL_REACH", "WALL_SAFETY"]


def obs_size(cfg, n_features: int) -> int:
    """Length of one agent's observation: the embodiment's own block (6 entries for the ground
    robots), the alive flag, the mission features, the neighbours, the obstacles and, by option,
    the expert action (``expert_in_obs``) and the agent's last ``obs_history`` actions, newest
    first (what a policy needs to correct a model error such as a current: its own commands
    beside its measured velocity)."""
    from .embodiment import EMBODIMENTS

    emb = EMBODIMENTS.get(cfg.drive)
    own = 6 if emb is None else emb.own_size
    a = 2 if emb is None else emb.action_dim_of(cfg)
    expert = a if cfg.expert_in_obs else 0
    return own + 1 + n_features + 3 * cfg.n_neighbours + 3 * cfg.n_obstacles + expert + \
        a * cfg.obs_history


def obs_slices(cfg, feature_names, own_names=None) -> dict:
    """Named slices of one agent's observation (the layout of the module docstring).

    Args:
        cfg: the mission config (``n_neighbours``, ``n_obstacles``, ``expert_in_obs``,
            ``obs_history``, ``drive``).
        feature_names: the mission's ``(name, width)`` features, in order.
        own_names: the embodiment's ``(name, width)`` own-state block (default: the ground
            robots' position, heading cos/sin, velocity).

    Returns:
        ``{name: slice}``: the own-state entries, ``alive``, each mission feature,
        ``neighbours`` (3 per neighbour: relative x, y, present), ``obstacles`` (3 per
        obstacle), then ``expert_action`` and ``action_history`` when enabled. In a centralized
        env's observation, agent i's entry ``j`` is at ``i * obs_dim + j``.
    """
    from .embodiment import EMBODIMENTS

    emb = EMBODIMENTS.get(cfg.drive)
    if own_names is None:
        own_names = getattr(emb, "own_names", (("position", 2), ("heading_cos_sin", 2),
                                               ("velocity", 2)))
    a = 2 if emb is None else emb.action_dim_of(cfg)
    blocks = list(own_names) + [("alive", 1)] + list(feature_names) + [
        ("neighbours", 3 * cfg.n_neighbours), ("obstacles", 3 * cfg.n_obstacles)]
    if cfg.expert_in_obs:
        blocks.append(("expert_action", a))
    if cfg.obs_history:
        blocks.append(("action_history", a * cfg.obs_history))
    out, i = {}, 0
    for name, width in blocks:
        if name in out:
            raise ValueError(f"obs_slices: the block name {name!r} appears twice")
        out[name] = slice(i, i + width)
        i += width
    return out


#: m, how far past the arena's edge a robot's centre can be while the walls hold it: the walls'
#: axes (:func:`~nsb_gym.envs.core.world.wall_segments`, WALL_RADIUS - 0.01 m outside the edge);
#: a centre that crossed an axis would be pushed out of the arena, not back in
WALL_REACH = 0.19
#: the fraction of the overlap that puts a robot's centre on a wall's axis (robot radius +
#: WALL_REACH) that one physics sub-step's sinking may reach for :func:`walls_hold` to hold
WALL_SAFETY = 0.5


def walls_hold(cfg) -> bool:
    """Whether the arena's walls certainly hold every robot of config ``cfg`` (its centre stays
    within :data:`WALL_REACH` of the arena), judged from the largest body speed ``u`` a robot's
    drive can give (the embodiment's speed limits x (1 + ``gain_spread``) + ``drift_speed``).

    Soft contacts: a robot driven into a wall sinks in by about ``u dt / beta +
    collision_slop`` (:mod:`nsb_gym.envs.core.world`); solid contacts: by at most one sub-step's
    travel ``u dt``. Either must stay within :data:`WALL_SAFETY` of the overlap that puts the
    centre on the wall's axis. False for vessels (force-driven, no certain speed bound): a
    current of 1 m/s takes soft Kheperas 15 cm past the edge, one of 4 m/s through the walls.
    """
    if cfg.drive == "vessel":
        return False
    import pymunk

    speed = max(float(cfg.max_speed), float(getattr(cfg, "robot_speed", 0.0))
                if cfg.drive == "antenna" else 0.0)
    u = speed * (1.0 + float(cfg.gain_spread)) + float(cfg.drift_speed)
    dt = float(cfg.dt_physics)
    if cfg.contacts == "solid":
        sink = u * dt
    else:
        beta = 1.0 - pymunk.Space().collision_bias ** dt
        sink = u * dt / beta + 5e-4  # the world's collision_slop
    return sink <= WALL_SAFETY * (float(cfg.robot_radius) + WALL_REACH)


def position_box(cfg, scenario):
    """``(xmin, ymin, xmax, ymax)`` m that every measured robot position of the mission stays in
    (the scenario's arena widened by :data:`WALL_REACH`), or None when nothing certainly bounds
    them: ``position_noise`` > 0 (Gaussian, unbounded) or walls that may not hold
    (:func:`walls_hold`)."""
    if cfg.position_noise > 0 or not walls_hold(cfg):
        return None
    x0, y0, x1, y1 = (float(v) for v in scenario.arena())
    r = WALL_REACH
    return (x0 - r, y0 - r, x1 + r, y1 + r)


def _obstacle_box(layout):
    """The box of the layout's static obstacles (points, segment ends), or None (no ball: a
    ball's speed, hence its position, has no certain bound)."""
    if layout.ball is not None:
        return None
    pts = [np.asarray(layout.points, float).reshape(-1, 2),
           np.asarray(layout.segments, float).reshape(-1, 2)]
    q = np.concatenate(pts, axis=0)
    if q.shape[0] == 0:
        return (0.0, 0.0, 0.0, 0.0)
    return (*q.min(axis=0), *q.max(axis=0))


def _relative(box_a, box_p):
    """(low (2,), high (2,)) of ``a - p`` for ``a`` in ``box_a`` and ``p`` in ``box_p``."""
    return (np.array([box_a[0] - box_p[2], box_a[1] - box_p[3]]),
            np.array([box_a[2] - box_p[0], box_a[3] - box_p[1]]))


def obs_bounds(cfg, scenario):
    """Per-entry bounds ``(low, high)`` (float32, ``obs_size`` each) of one agent's observation.

    Bounded where the physics gives a certain bound (the module docstring's table): the heading's
    cos and sin, the alive and present flags and the expert action and action history in [-1, 1];
    positions in :func:`position_box`, relative positions of neighbours and static obstacles from
    it; the mission features from :meth:`Scenario.feature_bounds`. Infinite: velocities (contact
    impulses and, with solid contacts, the drives' held loads carry a body past its drive's speed),
    everything that rests on positions :func:`position_box` cannot bound, and on a ball.
    Every interval contains 0 (a lost robot's entries); metre bounds are widened by 1e-4
    relative (at least 1e-4 m) so that float32 rounding stays inside.
    """
    from .embodiment import EMBODIMENTS

    emb = EMBODIMENTS.get(cfg.drive)
    sl = obs_slices(cfg, scenario.feature_names, getattr(emb, "own_names", None))
    size = obs_size(cfg, scenario.n_features)
    lo, hi = np.full(size, -np.inf), np.full(size, np.inf)
    unit = np.zeros(size, dtype=bool)  # exact bounds (not widened)

    def put(name, a, b, exact=False):
        if name in sl:
            s = sl[name]
            lo[s], hi[s] = a, b
            unit[s] = exact

    put("heading_cos_sin", -1.0, 1.0, True)
    put("alive", 0.0, 1.0, True)
    put("expert_action", -1.0, 1.0, True)
    put("action_history", -1.0, 1.0, True)
    box = position_box(cfg, scenario)
    # the (x, y, present) entries of each listed neighbour and obstacle, (count, 3)
    triples = {name: np.arange(sl[name].start, sl[name].stop).reshape(-1, 3)
               for name in ("neighbours", "obstacles")}
    for idx in triples.values():
        lo[idx[:, 2]], hi[idx[:, 2]] = 0.0, 1.0
        unit[idx[:, 2]] = True
    if box is not None:
        put("position", np.array(box[:2]), np.array(box[2:]))
        boxes = {"neighbours": box, "obstacles": _obstacle_box(scenario.layout())}
        for name, other in boxes.items():
            if other is not None and triples[name].size:
                a, b = _relative(other, box)
                lo[triples[name][:, :2]], hi[triples[name][:, :2]] = a, b
    flo, fhi = scenario.feature_bounds(box)
    c = sl["alive"].stop
    lo[c:c + scenario.n_features], hi[c:c + scenario.n_features] = flo, fhi
    lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
    pad = np.where(unit, 0.0, 1e-4 * np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi))))
    with np.errstate(invalid="ignore"):  # inf - inf never happens: pad is finite
        lo, hi = lo - pad, hi + pad
    return lo.astype(np.float32), hi.astype(np.float32)


def pair_sq_distances_batch(p: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """(B, n, n) squared distances between the robots of each environment, inf on the diagonal
    and for lost robots: dx^2 + dy^2, one coordinate at a time (no (B, n, n, 2) temporary), the
    values of the controllers' dense nearest-robot search."""
    x, y = p[..., 0], p[..., 1]
    d2 = x[:, :, None] - x[:, None, :]
    d2 *= d2
    dy = y[:, :, None] - y[:, None, :]
    dy *= dy
    d2 += dy
    n = p.shape[1]
    d2[:, np.arange(n), np.arange(n)] = np.inf
    if not alive.all():
        pair = alive[:, :, None] & alive[:, None, :]
        d2[~pair] = np.inf
    return d2


def kd_neighbours_batch(p: np.ndarray, alive: np.ndarray, k: int):
    """The ``k`` nearest robots in the arena of every robot in the arena, itself first, from one
    k-d tree per environment (large teams): distances (B, n, k) and slots (B, n, k), inf and -1
    where there is none (fewer robots than k, and every entry of a lost robot's row)."""
    from scipy.spatial import cKDTree

    B, n = alive.shape
    dist = np.full((B, n, k), np.inf)
    slot = np.full((B, n, k), -1, dtype=np.intp)
    for b in range(B):
        live = np.flatnonzero(alive[b])
        if live.size == 0:
            continue
        q = p[b, live]
        d, j = cKDTree(q).query(q, k=k)
        d, j = d.reshape(live.size, k), j.reshape(live.size, k)
        found = j < live.size
        dist[b, live] = np.where(found, d, np.inf)
        slot[b, live] = np.where(found, live[np.minimum(j, live.size - 1)], -1)
    return dist, slot


def nearest_robots(sim, p: np.ndarray, alive: np.ndarray, K: int):
    """The ``min(K, n - 1)`` nearest robots in the arena of each robot, nearest first: slots (B,
    n, kk) and whether each was found (B, n, kk). Up to ``_DENSE_ROBOTS_MAX`` (96) slots from
    the dense table (a stable sort: ties by slot); above, from the k-d trees. Both come from
    ``sim``'s per-snapshot caches, which the metrics share."""
    n = alive.shape[1]
    kk = max(0, min(K, n - 1))
    if n > _DENSE_ROBOTS_MAX:
        dist, slot = sim.kd_neighbours(p, alive, kk + 1)
        return np.maximum(slot[:, :, 1:kk + 1], 0), np.isfinite(dist[:, :, 1:kk + 1])
    d2 = sim.pair_sq_distances(p, alive)
    B = d2.shape[0]
    if kk <= _FEW:
        # kk argmin passes: each takes the first of the smallest, as the stable sort does (the
        # entries it does not find, all inf, are masked by ``found``)
        w = d2.copy()
        bi, ii = np.ogrid[:B, :n]
        j = np.empty((B, n, kk), dtype=np.intp)
        found = np.empty((B, n, kk), dtype=bool)
        for c in range(kk):
            jc = w.argmin(axis=2)
            j[:, :, c] = jc
            found[:, :, c] = w[bi, ii, jc] < np.inf
            w[bi, ii, jc] = np.inf
        return j, found
    j = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]
    return j, np.isfinite(d2[np.arange(B)[:, None, None], np.arange(n)[None, :, None], j])


_FEW = 4  # up to this many neighbours, repeated argmin passes beat sorting every row


def build_observations_batch(sim, features: np.ndarray, expert: np.ndarray | None) -> np.ndarray:
    """Observation tensor (B, n_robots, obs_size) float32 of a :class:`Sim` from its measured
    snapshot, every environment's rows laid out as the module docstring says (lost robots' rows
    0, neighbours and obstacles among the robots in the arena, nearest first)."""
    from .sim import segment_closest_points_batch

    cfg, snap, lay = sim.cfg, sim.snap, sim.layout
    B, n = snap.alive.shape
    n_feat = features.shape[2]
    # float64 entries rounded once to float32 as they are written (as a float64 table would be)
    out = np.zeros((B, n, obs_size(cfg, n_feat)), dtype=np.float32)
    alive = snap.alive
    p = snap.positions
    own = sim.embodiment.own_size
    out[..., 0:own] = sim.embodiment.observe_self(snap)
    out[..., own] = 1.0
    c = own + 1
    out[..., c:c + n_feat] = features
    c += n_feat
    K, M = cfg.n_neighbours, cfg.n_obstacles
    if K:
        blk = out[..., c:c + 3 * K].reshape(B, n, K, 3)
        kk = min(K, n - 1)
        if kk > 0:
            j, present = nearest_robots(sim, p, alive, K)
            q = p[np.arange(B)[:, None, None], j]  # (B, n, kk, 2)
            blk[:, :, :kk, :2] = np.where(present[..., None], q - p[:, :, None, :], 0.0)
            blk[:, :, :kk, 2] = present
        c += 3 * K
    if M:
        parts = []
        if lay.points.shape[0]:
            parts.append(np.broadcast_to(lay.points, (B, n) + lay.points.shape) - p[:, :, None, :])
        if lay.segments.shape[0]:
            parts.append(segment_closest_points_batch(p, lay.segments) - p[:, :, None, :])
        if snap.ball is not None:
            parts.append(snap.ball[:, None, None, :] - p[:, :, None, :])
        if parts:
            rel = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=2)
            blk = out[..., c:c + 3 * M].reshape(B, n, M, 3)
            mm = min(M, rel.shape[2])
            if rel.shape[2] == 1:
                blk[:, :, 0, :2] = rel[:, :, 0]
            else:
                d2 = np.einsum("bijk,bijk->bij", rel, rel)
                j = np.argsort(d2, axis=2, kind="stable")[:, :, :mm]
                blk[:, :, :mm, :2] = np.take_along_axis(rel, j[..., None], axis=2)
            blk[:, :, :mm, 2] = 1.0
        c += 3 * M
    if expert is not None:
        out[..., c:c + expert.shape[-1]] = expert
        c += expert.shape[-1]
    if cfg.obs_history:  # (k, B, n, a) newest first -> (B, n, a k)
        h = sim.action_history
        out[..., c:c + h.shape[0] * h.shape[-1]] = np.transpose(h, (1, 2, 0, 3)).reshape(
            h.shape[1], h.shape[2], -1)
    if not alive.all():
        out[~alive] = 0.0
    return out
