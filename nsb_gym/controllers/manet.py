r"""Mobile ad-hoc network of antennas (thesis 5.2): communication model, chain task, virtual chain.

Nodes. The thesis numbers the nodes i = 0 (the fixed base station), 1..n (the mobile antennas) and
n + 1 (the agent). Here the *controlled* nodes are the robots of a position array ``p`` (n, 2) or
(B, n, 2), as for every task of :mod:`nsb_gym.controllers`: a chain entry is a robot index into
``p`` (e.g. antennas in slots 0..n-1 and the agent robot in slot n). The base station is never a
robot: it is a fixed point (``base``, (2,) or one per env (B, 2)) and enters a link as the
endpoint code :data:`BASE`. An agent that is not controlled (a human) is still given a slot of
``p``: with ``owned=True`` rows (below) no task ever moves a row's far endpoint.

Communication model (5.11-5.15).

* Range (5.11): :func:`transmission_range` ``r_max = r_ref (pw / pw_ref)^(1/alpha)``, the range at
  which the received power of a free-space (``alpha = 2``) or log-distance (``alpha`` > 2)
  path-loss channel falls to the receiver's threshold; ``r_ref`` is the range at the reference
  power (the thesis' 24 m at ``pw = pw_ref = 1``). So with ``alpha = 2`` halving the
  power shrinks the range by sqrt(2). The thesis leaves the function open; this is the model
  chosen here.
* Comfort zone (5.12): :func:`comfort_zone` gives ``d_max = (1 - Delta) r_max`` and ``d_min``;
  the thesis' values are r_max = 24 m, d_max = 16 m (Delta = 1/3), d_min = 6 m.
* Graph: :func:`link_graph` ``g_ij = 1`` iff ``|p_j - p_i| <= r_max,i`` (p_j inside I_i, a closed
  disc), ``g_ii = 0``; asymmetric when the ranges differ. Row i is what node i reaches directly.
* Bridge (5.13-5.15): :func:`bridge` decides ``c_ij c_ji != 0`` by breadth-first search (a
  boolean frontier, at most N - 1 steps, batched over envs), and returns the hop counts of the
  shortest paths both ways. **Erratum**: (5.13) sums ``C = G + ... + G^n`` with n the number of
  antennas, but the graph has N = n + 2 nodes, and the base reaches the agent through all n
  antennas in n + 1 hops, a term (5.13) leaves out (with one antenna, C = G misses base ->
  antenna -> agent). Reachability needs the powers up to G^(N-1); the search uses every length.

Chain connection task (5.16-5.18): :class:`ChainConnection`, one row per link, the link distance
outside the comfort band and 0 inside it (the row is then switched off). See the class.

Virtual chain (5.2.4): :func:`virtual_chain` re-forms the chain order k from the base, greedily
(closest antenna in range of the current node), keeps the previous order when the greedy chain
cannot include every antenna, and links the agent to its closest antenna.

Dynamic priorities (5.2.3): :func:`dynamic_priorities` lists every antenna's stack (obstacles,
next antenna, previous antenna; the antenna closest to the agent puts "keep the agent" second),
and the agent's; :func:`priority_links` turns the list into one link table per priority level, so
that the per-antenna stacks become one team stack (see :func:`priority_links`).

Everything here is pure NumPy. Arrays use the conventions of :mod:`nsb_gym.controllers.tasks`:
positions in m, batches ``p`` (B, n, 2) with ``alive`` (B, n), and bad shapes or non-finite values
raise :class:`~nsb_gym.controllers.errors.InvalidInput` naming the argument.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_alive, as_batch_vector, as_positions, as_vector
from .errors import InvalidInput, TaskDefinitionError
from .tasks import Task

__all__ = [
    "BASE", "NONE", "OBSTACLES", "NEXT", "PREVIOUS", "KEEP_AGENT", "COMFORT", "GOAL",
    "transmission_range", "comfort_zone", "link_graph", "hops_from", "bridge", "Bridge",
    "virtual_chain", "VirtualChain", "chain_links", "agent_link", "link_limits",
    "ChainConnection", "dynamic_priorities", "priority_links", "ORDERS",
]

#: link endpoint code of the base station (a fixed point, never a robot)
BASE = -2
#: padding code: no robot (the end of a shorter chain, a missing link, no antenna)
NONE = -1

#: task kinds of :func:`dynamic_priorities`
OBSTACLES = "obstacles"   # obstacle (and collision) avoidance, other None
NEXT = "next"             # keep the next antenna k_j+1 in the comfort zone, other = k_j+1
PREVIOUS = "previous"     # keep the previous node k_j-1 (BASE for k_1), other = k_j-1
KEEP_AGENT = "agent"      # the antenna closest to the agent keeps it, other = the agent's slot
COMFORT = "comfort"       # the agent stays in its closest antenna's comfort zone, other = it
GOAL = "goal"             # the agent's own mission (goal or path), other None

_LINK_KINDS = (NEXT, PREVIOUS, KEEP_AGENT, COMFORT)

#: antenna stack orders of :func:`dynamic_priorities`
ORDERS = ("thesis", "anchored")


# ------------------------------------------------------------------------------------------------
# validation helpers
# ------------------------------------------------------------------------------------------------
def _finite_array(x, name: str, dtype=np.float64) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{name}: expected a numeric array, got {type(x).__name__}") from exc
    if not np.isfinite(a).all():
        raise InvalidInput(f"{name}: contains NaN or inf")
    return a


def _int_array(x, name: str) -> np.ndarray:
    """``x`` as an int64 array; integer-valued input only (no bools, no fractions)."""
    a = np.asarray(x)
    if a.dtype == bool or a.dtype == object:
        raise InvalidInput(f"{name}: expected integer node indices, got dtype {a.dtype}")
    if a.dtype.kind == "f":
        if not np.isfinite(a).all():
            raise InvalidInput(f"{name}: contains NaN or inf")
        if a.size and not np.array_equal(a, np.round(a)):
            raise InvalidInput(f"{name}: expected integer node indices, got fractional values")
    elif a.dtype.kind not in "iu":
        raise InvalidInput(f"{name}: expected integer node indices, got dtype {a.dtype}")
    return a.astype(np.int64)


def _points(x, name: str, B=None):
    """A (2,) point or (B, 2) points as a (B or 1, 2) float array and whether it is per env."""
    a = _finite_array(x, name)
    if a.shape == (2,):
        return a[None], False
    if a.ndim == 2 and a.shape[1] == 2 and a.shape[0] >= 1 and (B is None or a.shape[0] == B):
        return a, True
    want = "(2,)" if B is None else f"(2,) or ({B}, 2)"
    raise InvalidInput(f"{name}: expected a point of shape {want} in m, got {a.shape}")


def _positions(x, name: str):
    """(n, 2) or (B, n, 2) finite positions as (B, n, 2) and whether a batch was given."""
    a = _finite_array(x, name)
    if a.ndim == 2 and a.shape[1] == 2 and a.shape[0] >= 1:
        return a[None], False
    if a.ndim == 3 and a.shape[2] == 2 and a.shape[0] >= 1 and a.shape[1] >= 1:
        return a, True
    raise InvalidInput(f"{name}: expected (n, 2) or (B, n, 2) planar positions in m, got {a.shape}")


def _per_node(x, B: int, N: int, name: str, positive: bool = True) -> np.ndarray:
    """A scalar, (N,) or (B, N) per-node value as (B, N)."""
    a = _finite_array(x, name)
    if a.shape not in ((), (N,), (B, N)):
        raise InvalidInput(f"{name}: expected a scalar, ({N},) or ({B}, {N}), got {a.shape}")
    if positive and (a <= 0).any():
        raise InvalidInput(f"{name}: must be > 0")
    return np.broadcast_to(a, (B, N)).astype(np.float64)


# ------------------------------------------------------------------------------------------------
# communication model (5.11-5.15)
# ------------------------------------------------------------------------------------------------
def transmission_range(power, r_ref: float = 24.0, power_ref: float = 1.0,
                       path_loss_exponent: float = 2.0) -> np.ndarray:
    """Transmission radius r_max,i (5.11) of an antenna at power level ``power`` (any shape).

    The received power of a log-distance path-loss channel falls as ``pw / d^alpha``; it meets the
    receiver's threshold up to ``r_max = r_ref (pw / pw_ref)^(1/alpha)``. ``alpha = 2`` is free
    space (so ``r_max = r_ref sqrt(pw / pw_ref)``); ``r_ref`` (m) is the range at the reference
    power, 24 m in the thesis' simulations (5.2.5). Returns float64 of ``power``'s shape.
    """
    pw = _finite_array(power, "power")
    if (pw <= 0).any():
        raise InvalidInput("power: transmission power levels must be > 0")
    for value, name in ((r_ref, "r_ref"), (power_ref, "power_ref"),
                        (path_loss_exponent, "path_loss_exponent")):
        v = float(_finite_array(value, name))
        if v <= 0:
            raise InvalidInput(f"{name}: must be finite and > 0, got {value}")
    return float(r_ref) * (pw / float(power_ref)) ** (1.0 / float(path_loss_exponent))


def comfort_zone(r_max, delta: float = 1.0 / 3.0, d_min=6.0):
    """``(d_min, d_max)`` of the comfort zone (5.12): ``d_max = (1 - delta) r_max``, 0 < delta < 1.

    ``r_max`` and ``d_min`` broadcast (any shapes); the thesis' 24 m, 1/3, 6 m give 16 m. Raises
    :class:`InvalidInput` unless ``0 < d_min < d_max`` everywhere.
    """
    r = _finite_array(r_max, "r_max")
    dl = float(_finite_array(delta, "delta"))
    if not 0.0 < dl < 1.0:
        raise InvalidInput(f"delta: expected 0 < delta < 1, got {delta}")
    dmin, dmax = np.broadcast_arrays(_finite_array(d_min, "d_min"), (1.0 - dl) * r)
    if (dmin <= 0).any() or (dmin >= dmax).any():
        raise InvalidInput("d_min: expected 0 < d_min < d_max = (1 - delta) r_max")
    return dmin.copy(), dmax.copy()


def link_graph(p: ArrayLike, r_max: ArrayLike, alive: ArrayLike | None = None) -> np.ndarray:
    """Direct-communication graph G (5.13): ``g_ij = |p_j - p_i| <= r_max,i``, ``g_ii = 0``.

    Args:
        p: node positions (N, 2) or (B, N, 2) in m (stack the base, antennas and agent in any
            order the caller keeps, e.g. the thesis' 0, 1..n, n + 1).
        r_max: transmission radius of each node: a scalar, (N,) or (B, N) (m, > 0).
        alive: optional (B, N) bool (only with a batch): dead nodes have no links.

    Returns:
        (N, N) bool, or (B, N, N) for a batch; row i holds the nodes inside I_i.
    """
    P, batch = _positions(p, "p")
    B, N = P.shape[:2]
    if not batch and alive is not None:
        raise InvalidInput("alive: applies to a batch p (B, N, 2) only")
    al = as_alive(alive, (B, N))
    r = _per_node(r_max, B, N, "r_max")
    d = P[:, None, :, :] - P[:, :, None, :]  # d[b, i, j] = p_j - p_i
    G = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) <= r[:, :, None]
    G &= al[:, :, None] & al[:, None, :]
    idx = np.arange(N)
    G[:, idx, idx] = False
    return G if batch else G[0]


def _graph(G, name: str = "G"):
    a = np.asarray(G)
    if a.dtype != bool:
        if a.dtype.kind not in "iuf" or not np.isin(a, (0, 1)).all():
            raise InvalidInput(f"{name}: expected a 0/1 or bool adjacency matrix, got dtype "
                               f"{a.dtype}")
        a = a.astype(bool)
    if a.ndim == 2 and a.shape[0] == a.shape[1] and a.shape[0] >= 1:
        return a[None], False
    if a.ndim == 3 and a.shape[1] == a.shape[2] and a.shape[1] >= 1 and a.shape[0] >= 1:
        return a, True
    raise InvalidInput(f"{name}: expected a square (N, N) or (B, N, N) adjacency, got {a.shape}")


def _node(i, B: int, N: int, name: str) -> np.ndarray:
    a = _int_array(i, name)
    if a.shape not in ((), (B,)):
        raise InvalidInput(f"{name}: expected a node index or one per env ({B},), got {a.shape}")
    if ((a < 0) | (a >= N)).any():
        raise InvalidInput(f"{name}: node index out of range 0..{N - 1}")
    return np.broadcast_to(a, (B,))


def hops_from(G, source) -> np.ndarray:
    """Hop counts of the shortest paths from ``source`` to every node, by breadth-first search.

    ``G`` (N, N) or (B, N, N) bool (row i: the nodes i reaches in one hop), ``source`` a node
    index or one per env (B,). Returns (N,) or (B, N) int64: 0 at the source, -1 where
    unreachable. The frontier (B, N) advances one hop per step, at most N - 1 steps, each a
    batched (B, N) x (B, N, N) product: no matrix powers.
    """
    A, batch = _graph(G)
    B, N = A.shape[:2]
    src = _node(source, B, N, "source")
    Af = A.astype(np.float64)
    idx = np.arange(N)
    Af[:, idx, idx] = 0.0  # g_ii = 0 by definition
    hops = np.full((B, N), -1, dtype=np.int64)
    envs = np.arange(B)
    hops[envs, src] = 0
    frontier = idx[None, :] == src[:, None]
    seen = frontier.copy()
    for k in range(1, N):
        nxt = (np.matmul(frontier[:, None, :].astype(np.float64), Af)[:, 0] > 0) & ~seen
        if not nxt.any():
            break
        hops[nxt] = k
        seen |= nxt
        frontier = nxt
    return hops if batch else hops[0]


class Bridge(NamedTuple):
    """Result of :func:`bridge`: (B,) arrays, or scalars-as-0-d arrays for one graph."""

    #: c_ij c_ji != 0 (5.14): messages get from i to j and from j to i
    connected: np.ndarray
    #: hops of the shortest path i -> j (-1: none)
    hops_ij: np.ndarray
    #: hops of the shortest path j -> i (-1: none)
    hops_ji: np.ndarray


def bridge(G: ArrayLike, i: ArrayLike, j: ArrayLike) -> Bridge:
    """Bi-directional radio bridge between nodes ``i`` and ``j`` (5.14-5.15), by reachability.

    Equivalent to ``c_ij c_ji != 0`` with ``C = G + G^2 + ... + G^(N-1)`` (N nodes; see the module
    erratum on the upper limit of (5.13)), computed by two breadth-first searches
    (:func:`hops_from`), never by matrix powers. ``i``, ``j``: node indices or one per env (B,).
    For ``i == j`` the bridge holds with 0 hops (the literal c_ii counts closed walks instead).
    """
    A, batch = _graph(G)
    B, N = A.shape[:2]
    ii, jj = _node(i, B, N, "i"), _node(j, B, N, "j")
    envs = np.arange(B)
    hij = hops_from(A, ii)[envs, jj]
    hji = hops_from(A, jj)[envs, ii]
    ok = (hij >= 0) & (hji >= 0)
    if batch:
        return Bridge(ok, hij, hji)
    return Bridge(ok[0], hij[0], hji[0])


# ------------------------------------------------------------------------------------------------
# virtual chain (5.2.4)
# ------------------------------------------------------------------------------------------------
class VirtualChain(NamedTuple):
    """Result of :func:`virtual_chain` ((n,) and scalars for one env, a leading B for a batch)."""

    #: chain order k_1..k_n (antenna indices, NONE-padded after the last one), (B, n) int64
    chain: np.ndarray
    #: True where the greedy chain reached every (alive) antenna and is the one returned
    reformed: np.ndarray
    #: the antenna the agent links to: its closest (alive) antenna, NONE if there is none
    agent_antenna: np.ndarray


def _as_chain(chain, B: int, n: int, name: str) -> np.ndarray:
    """A (L,) or (B, L) NONE-padded chain of distinct indices < n, as (B, L)."""
    c = _int_array(chain, name)
    if c.ndim == 1:
        c = np.broadcast_to(c, (B, c.shape[0]))
    if c.ndim != 2 or c.shape[0] != B or c.shape[1] < 1:
        raise InvalidInput(f"{name}: expected a chain (L,) or one per env ({B}, L), got "
                           f"{np.shape(chain)}")
    _check_chain(c, name, n)
    return c


def _check_chain(c: np.ndarray, name: str, n=None) -> None:
    """(B, L) chain: entries >= NONE, NONE only as trailing padding, no repeated robot."""
    if (c < NONE).any():
        raise InvalidInput(f"{name}: entries must be robot indices >= 0, or {NONE} as padding")
    if n is not None and (c >= n).any():
        raise InvalidInput(f"{name}: robot index {int(c.max())} out of range for n = {n}")
    pad = c == NONE
    if (pad[:, :-1] & ~pad[:, 1:]).any():
        raise InvalidInput(f"{name}: {NONE} pads the end of a chain only (found a robot after it)")
    srt = np.sort(np.where(pad, NONE - 1 - np.arange(c.shape[1]), c), axis=1)
    if (srt[:, 1:] == srt[:, :-1]).any():
        raise InvalidInput(f"{name}: a robot appears twice in one chain")


def _search_chain(q, r_nodes, alive, limit):
    """A chain from the base through every alive antenna, by a closest-first depth-first search
    with backtracking (at most ``limit`` node expansions), or None. ``q`` (1 + n, 2) the base and
    the antennas, ``r_nodes`` (1 + n,) their ranges, ``alive`` (n,)."""
    n = q.shape[0] - 1
    d = np.hypot(q[:, None, 0] - q[None, :, 0], q[:, None, 1] - q[None, :, 1])
    reach = d <= r_nodes[:, None]
    order = np.argsort(d[:, 1:], axis=1, kind="stable")  # closest first, ties to the lower index
    want = int(alive.sum())
    used = ~alive.copy()
    path = []
    budget = [int(limit)]

    def grow(cur):
        if len(path) == want:
            return True
        if budget[0] <= 0:
            return False
        budget[0] -= 1
        for j in order[cur]:
            if used[j] or not reach[cur, 1 + j]:
                continue
            used[j] = True
            path.append(int(j))
            if grow(1 + j):
                return True
            used[j] = False
            path.pop()
        return False

    return path if grow(0) else None


def virtual_chain(base: ArrayLike, antennas: ArrayLike, agent: ArrayLike, r_max: ArrayLike,
                  previous: ArrayLike | None = None, alive: ArrayLike | None = None,
                  search: int = 0) -> VirtualChain:
    """Re-form the virtual chain of 5.2.4, batched over envs.

    1. From the base k_0 pick the closest antenna inside I_0, make it k_1 (current);
    2. from the current antenna k_j pick the closest remaining antenna inside I_kj as k_j+1;
    3. repeat until no antenna remains; if the chain cannot include every antenna keep
       ``previous`` (k(t_k) := k(t_k-1));
    4. link the agent to its closest antenna (not necessarily k_n; no range condition).

    Args:
        base: base station (2,) or one per env (B, 2), m.
        antennas: (n, 2) or (B, n, 2) antenna positions, m.
        agent: (2,) or (B, 2) agent position, m.
        r_max: radius of I_i (5.11): a scalar, or (n + 1,) or (B, n + 1) with the base first and
            then the antennas in their order. "Inside" is ``<=`` as in :func:`link_graph`; pass
            d_max instead for the operative margin of (5.12).
        previous: the chain in force, (n,) or (B, n) antenna indices NONE-padded, or None.
        alive: optional (B, n) bool: lost antennas are left out (the chain spans the alive ones).
        search: 0 (the thesis' rule, above). > 0 (ours): where the greedy chain cannot include
            every antenna, a closest-first depth-first search with backtracking looks for a
            chain through all of them (at most ``search`` node expansions per env) before the
            previous chain is kept. The greedy chain is a path that can dead-end while another
            order spans every antenna; the search finds that order (a loop over those envs).

    Returns:
        :class:`VirtualChain`. Where the chain cannot be completed, ``previous`` is returned (as
        given: it may name lost antennas, whose links :class:`ChainConnection` then drops), or the
        partial greedy chain if ``previous`` is None; ``reformed`` is False there. Ties go to the
        lower antenna index.
    """
    A, batch = _positions(antennas, "antennas")
    B, n = A.shape[:2]
    if not batch:
        if alive is not None:
            raise InvalidInput("alive: applies to a batch of antennas (B, n, 2) only")
    b0, _ = _points(base, "base", B)
    ag, _ = _points(agent, "agent", B)
    b0 = np.broadcast_to(b0, (B, 2))
    ag = np.broadcast_to(ag, (B, 2))
    r = _per_node(r_max, B, n + 1, "r_max")
    al = as_alive(alive, (B, n))
    if isinstance(search, bool) or not isinstance(search, (int, np.integer)) or search < 0:
        raise InvalidInput(f"search: expected an integer >= 0 (node expansions), got {search!r}")
    prev = None if previous is None else _as_chain(previous, B, n, "previous")
    if prev is not None and prev.shape[1] != n:
        raise InvalidInput(f"previous: expected {n} entries per chain, got {prev.shape[1]}")
    envs = np.arange(B)
    chain = np.full((B, n), NONE, dtype=np.int64)
    remaining = al.copy()
    cur = b0.copy()
    reach = r[:, 0].copy()
    going = np.ones(B, dtype=bool)
    for j in range(n):
        d = np.hypot(A[..., 0] - cur[:, None, 0], A[..., 1] - cur[:, None, 1])
        cand = remaining & (d <= reach[:, None]) & going[:, None]
        has = cand.any(axis=1)
        if not has.any():
            break
        pick = np.argmin(np.where(cand, d, np.inf), axis=1)
        chain[has, j] = pick[has]
        remaining[envs[has], pick[has]] = False
        cur = np.where(has[:, None], A[envs, pick], cur)
        reach = np.where(has, r[envs, 1 + pick], reach)
        going = has
    reformed = ~remaining.any(axis=1)
    if search and not reformed.all():
        q = np.concatenate([b0[:, None, :], A], axis=1)
        for b in np.flatnonzero(~reformed):
            path = _search_chain(q[b], r[b], al[b], search)
            if path is not None:
                chain[b] = NONE
                chain[b, :len(path)] = path
                reformed[b] = True
    if prev is not None:
        chain = np.where(reformed[:, None], chain, prev)
    da = np.hypot(A[..., 0] - ag[:, None, 0], A[..., 1] - ag[:, None, 1])
    closest = np.argmin(np.where(al, da, np.inf), axis=1)
    closest = np.where(al.any(axis=1), closest, NONE)
    if batch:
        return VirtualChain(chain, reformed, closest)
    return VirtualChain(chain[0], reformed[0], closest[0])


# ------------------------------------------------------------------------------------------------
# link tables
# ------------------------------------------------------------------------------------------------
def chain_links(chain, side: str = PREVIOUS, antenna=None) -> np.ndarray:
    """Link table of a chain: rows ``(head, tail)``, the row's vector being ``p_head - p_tail``.

    Args:
        chain: k_1..k_L robot indices in chain order from the base, (L,) or one per env (B, L),
            NONE (-1) padding the end of a shorter chain.
        side: ``"previous"`` (5.17): slot j links k_j to k_j-1, the first to :data:`BASE`;
            ``"next"``: slot j links k_j to k_j+1 (no link for the last antenna).
        antenna: None, one slot per chain position (L rows); or a robot index: only that antenna's
            link on ``side``, wherever it stands in each env's chain (1 row; missing where it is
            not in the chain or, for ``"next"``, is the last).

    Returns:
        (m, 2) or (B, m, 2) int64; a missing link is (NONE, NONE).
    """
    if side not in (PREVIOUS, NEXT):
        raise InvalidInput(f"side: expected {PREVIOUS!r} or {NEXT!r}, got {side!r}")
    c = _int_array(chain, "chain")
    batch = c.ndim == 2
    if c.ndim == 1:
        c = c[None]
    if c.ndim != 2 or c.shape[1] < 1:
        raise InvalidInput(f"chain: expected (L,) or (B, L) robot indices, got {np.shape(chain)}")
    _check_chain(c, "chain")
    B, L = c.shape
    if side == PREVIOUS:
        other = np.concatenate([np.full((B, 1), BASE), c[:, :-1]], axis=1)
    else:
        other = np.concatenate([c[:, 1:], np.full((B, 1), NONE)], axis=1)
    ok = (c >= 0) & (other != NONE)
    links = np.stack([np.where(ok, c, NONE), np.where(ok, other, NONE)], axis=-1)
    if antenna is not None:
        a = _int_array(antenna, "antenna")
        if a.shape != () or a < 0:
            raise InvalidInput(f"antenna: expected one robot index >= 0, got {antenna!r}")
        at = (c == int(a)) & ok
        j = np.argmax(at, axis=1)
        sel = links[np.arange(B), j]
        links = np.where(at.any(axis=1)[:, None], sel, NONE)[:, None, :]
    return links if batch else links[0]


def agent_link(agent_antenna, agent: int, holder: str = "antenna") -> np.ndarray:
    """The one-row link table between the agent and its antenna (5.2.3).

    ``holder="antenna"``: the antenna keeps the agent in its comfort zone (row head = antenna);
    ``holder="agent"``: the agent stays in the antenna's comfort zone (head = agent). The
    antenna is an index or one per env (B,) (NONE: no link). Returns (1, 2) or (B, 1, 2).
    """
    a = _int_array(agent_antenna, "agent_antenna")
    g = _int_array(agent, "agent")
    if g.shape != () or g < 0:
        raise InvalidInput(f"agent: expected one robot index >= 0, got {agent!r}")
    if a.ndim > 1 or (a < NONE).any():
        raise InvalidInput("agent_antenna: expected a robot index or one per env (B,), NONE for "
                           "none")
    if (a == g).any():
        raise InvalidInput("agent_antenna: the agent cannot be its own antenna")
    if holder not in ("antenna", "agent"):
        raise InvalidInput(f"holder: expected 'antenna' or 'agent', got {holder!r}")
    g = np.broadcast_to(g, a.shape)
    pair = np.stack([a, g] if holder == "antenna" else [g, a], axis=-1)
    pair = np.where((a >= 0)[..., None], pair, NONE)
    return pair[..., None, :] if a.ndim else pair[None, :]


def link_limits(links, d_min, d_max, base_d_min=None, base_d_max=None):
    """Per-link comfort limits from per-node ones.

    A link's d_max is the smaller d_max of its two ends (both must hear each other) and its d_min
    the larger d_min (neither may be crowded). ``links`` (m, 2) or (B, m, 2) as
    :func:`chain_links`; ``d_min``, ``d_max`` per robot (n,) or (B, n); ``base_d_min``,
    ``base_d_max`` scalars for the base (defaults: no constraint from the base). Returns
    ``(d_min, d_max)`` per link slot, (m,) or (B, m) (missing links: the robots' extreme values,
    which never matter), for :class:`ChainConnection`.
    """
    lk = _links_array(links, "links")
    batch = lk.ndim == 3
    lk = lk if batch else lk[None]
    B = lk.shape[0]
    lo = _finite_array(d_min, "d_min")
    hi = _finite_array(d_max, "d_max")
    if lo.ndim not in (1, 2) or hi.shape != lo.shape:
        raise InvalidInput(f"d_min, d_max: expected matching (n,) or (B, n), got {lo.shape} and "
                           f"{hi.shape}")
    n = lo.shape[-1]
    lo = np.broadcast_to(lo, (B, n)) if lo.ndim == 1 else lo
    hi = np.broadcast_to(hi, (B, n)) if hi.ndim == 1 else hi
    if lo.shape[0] != B:
        raise InvalidInput(f"d_min: {lo.shape[0]} envs but the links have {B}")
    if int(lk.max(initial=NONE)) >= n:
        raise InvalidInput(f"links: robot index {int(lk.max())} out of range for n = {n}")
    envs = np.arange(B)[:, None]
    h, t = lk[..., 0], lk[..., 1]
    hc, tc = np.maximum(h, 0), np.maximum(t, 0)
    bl = -np.inf if base_d_min is None else float(_finite_array(base_d_min, "base_d_min"))
    bh = np.inf if base_d_max is None else float(_finite_array(base_d_max, "base_d_max"))
    t_lo = np.where(t == BASE, bl, lo[envs, tc])
    t_hi = np.where(t == BASE, bh, hi[envs, tc])
    out_lo = np.where(h >= 0, np.maximum(lo[envs, hc], t_lo), lo.min())
    out_hi = np.where(h >= 0, np.minimum(hi[envs, hc], t_hi), hi.max())
    return (out_lo, out_hi) if batch else (out_lo[0], out_hi[0])


def _links_array(links, name: str) -> np.ndarray:
    lk = _int_array(links, name)
    if lk.ndim not in (2, 3) or lk.shape[-1] != 2 or lk.shape[-2] < 1 or lk.shape[0] < 1:
        raise InvalidInput(f"{name}: expected (m, 2) or (B, m, 2) (head, tail) pairs, got "
                           f"{np.shape(links)}")
    h, t = lk[..., 0], lk[..., 1]
    if (h < NONE).any():
        raise InvalidInput(f"{name}: a head must be a robot index >= 0 or {NONE} (missing)")
    if (t < BASE).any():
        raise InvalidInput(f"{name}: a tail must be a robot index >= 0, BASE ({BASE}) or {NONE}")
    if ((h == NONE) != (t == NONE)).any():
        raise InvalidInput(f"{name}: a missing link is ({NONE}, {NONE}); got one end missing")
    if ((h == t) & (h >= 0)).any():
        raise InvalidInput(f"{name}: a link joins a robot to itself")
    return lk


# ------------------------------------------------------------------------------------------------
# the chain connection task (5.16-5.18)
# ------------------------------------------------------------------------------------------------
class _ChainState:
    """Prepared links of a batch (B = 1 for the single path).

    ``head``, ``tail`` (B, m) robot indices (clipped to 0 where not a robot); ``ctrl`` (B, m)
    whether the tail is a robot whose columns the row acts on; ``rows`` (B, m) the active rows
    (link exists, both ends alive, distance outside the open band); ``dist`` (B, m); ``u`` (B, m)
    complex unit vectors of the active rows (0 elsewhere and for coincident ends); ``sig``,
    ``sd`` (B, m) the value (5.17) and the desired value (5.18); pseudo-inverse data: ``inv``
    (B, m) damped 1 / |row|^2 when the rows are orthogonal (``U`` None), else the Gram
    eigenvectors ``U`` (B, m, m) with ``inv`` the damped inverse eigenvalues.
    """

    __slots__ = ("B", "n", "m", "alive", "head", "tail", "ctrl", "tail_robot", "rows", "dist",
                 "u", "sig", "sd", "inv", "U")


class ChainConnection(Task):
    r"""Chain connection (5.16-5.18): keep linked nodes in each other's comfort zone.

    Rows are link slots; row ``a`` links robot ``head`` to ``tail`` (a robot, or the fixed base
    :data:`BASE`), ``r = p_head - p_tail``:

    .. math:: \sigma_a = |r| \text{ if } |r| \le d_{min} \text{ or } |r| \ge d_{max},
              \text{ else } 0; \qquad \sigma_{d,a} = d_{min},\ d_{max} \text{ or } 0

    (5.17)-(5.18). Inside the open band the row is *switched off* (zero value, error, velocity,
    identity projector), like an inactive obstacle row. Outside it the velocity (3.6) drives the
    distance back to the band edge it crossed: two antennas too far apart are pulled to d_max.

    **Erratum** (Jacobian). The thesis writes :math:`J_{c,i} = r^T`; with :math:`\sigma = |r|`
    the exact derivative is :math:`r^T / |r|` (a unit row, checked by finite differences). This
    class uses the unit row :math:`\hat r^T` (r^T would scale the task gain by the distance).
    Coincident ends (|r| = 0 <= d_min) have no direction: a zero row (damped), never NaN.

    Ownership (``owned``). ``owned=False`` (default): a row is a function of both ends, with
    :math:`+\hat r^T` on the head's columns and :math:`-\hat r^T` on the tail's (the base is
    fixed): the exact derivative, the centralized task (5.16). Rows sharing a robot (consecutive
    links of a chain) are coupled; the pseudo-inverse is then :math:`J^T (J J^T)^{-1}` through the
    eigenvectors of the (m, m) Gram matrix :math:`J J^T` (m link slots; never a 2n x 2n matrix),
    with the variable damping of :mod:`~nsb_gym.controllers.tasks` on every singular value.
    ``owned=True``: the row belongs to its head, the antenna whose stack holds it (the thesis'
    decentralized scheme: each antenna commands itself, the other end is a measured point);
    :meth:`jacobian` is :math:`\hat r^T` on the head only and :meth:`full_jacobian` the exact
    derivative. Rows of different heads are then orthogonal; when no two active rows share a
    column the pseudo-inverse is the closed, row-wise :math:`\hat r / |\hat r|^2` (either mode).

    Which links. Give ``chain`` (the virtual chain k_1..k_L as robot indices into ``p``, (L,), or
    one per env (B, L) NONE-padded at the end) with ``side`` and ``antenna`` as in
    :func:`chain_links`: ``side="previous"`` the links of (5.17) (k_1 to the base), ``"next"``
    the variant to k_j+1; ``antenna=a`` restricts the task to antenna a's link (1 row), the
    per-antenna stacks of 5.2.3. Or give ``links`` directly, (m, 2) or (B, m, 2) (head, tail)
    pairs (e.g. :func:`agent_link`, :func:`priority_links`). ``chain`` and ``links`` can be
    re-set between calls (the chain re-forms, 5.2.4).

    Args:
        chain: the chain (see above), or None with ``links``.
        side: ``"previous"`` or ``"next"`` (with ``chain``).
        antenna: None or one robot index (with ``chain``).
        links: explicit link table, or None with ``chain``.
        base: base station position, (2,), or one per env (B, 2) for batches, m.
        d_min: the comfort zone's inner radius, a scalar, or per link slot (m,) or (B, m)
            (see :func:`link_limits`), m.
        d_max: its outer radius, (1 - Delta) r_max (5.12); same forms, > d_min.
        owned: see above.
        gain: Lambda, a scalar or an (m, m) matrix.

    Shapes: value, error (m,), velocity (n, 2), and with a leading B for batches ``p`` (B, n, 2)
    with ``alive`` (B, n), env b equal to the single call on ``p[b][alive[b]]`` with the links
    renumbered (a link with a lost end is missing). ``sigma_d``: None (5.18, recommended), or
    explicit values (a scalar, (m,), (B, m)) that replace it in the active rows only. The task
    value's slots are fixed (m = link slots), so one shape serves every geometry.
    """

    scalar_sigma_ok = True

    def __init__(self, chain: ArrayLike | None = None, *, side: str = PREVIOUS,
                 antenna: int | None = None, links: ArrayLike | None = None,
                 base: ArrayLike = (0.0, 0.0), d_min: ArrayLike = 6.0, d_max: ArrayLike = 16.0,
                 owned: bool = False, gain: ArrayLike = 1.0, **kwargs: Any):
        super().__init__(gain, **kwargs)
        if (chain is None) == (links is None):
            raise TaskDefinitionError("chain, links: give exactly one of them")
        self.owned = bool(owned)
        self.per_vehicle = self.owned
        self._side, self._antenna = side, antenna
        self.base = base
        # the comfort band (self._lo, self._hi) is set by set_limits below, after the links
        if chain is not None:
            self.chain = chain
        elif links is not None:  # always, given the check above
            self.links = links
        self.set_limits(d_min, d_max)

    # ------------------------------------------------------------------ configuration
    @property
    def chain(self) -> np.ndarray | None:
        """The chain the links come from ((L,) or (B, L), a copy), or None if set by links."""
        return None if self._chain is None else self._chain.copy()

    @chain.setter
    def chain(self, chain: ArrayLike) -> None:
        lk = chain_links(chain, self._side, self._antenna)
        self._set_links(lk)
        self._chain = _int_array(chain, "chain").copy()

    @property
    def links(self) -> np.ndarray:
        """The link table in force, (m, 2) or (B, m, 2) (head, tail), a copy."""
        return self._links.copy()

    @links.setter
    def links(self, links: ArrayLike) -> None:
        self._set_links(_links_array(links, "links"))
        self._chain = None

    def _set_links(self, lk):
        if getattr(self, "_links", None) is not None and lk.shape[-2] != self._links.shape[-2]:
            m = lk.shape[-2]
            for lim in (self._lo, self._hi):
                if lim is not None and lim.ndim and lim.shape[-1] != m:
                    raise InvalidInput(f"links: {m} slots, but d_min/d_max were set per slot "
                                       f"for {lim.shape[-1]}; call set_limits")
        self._links = lk.copy()

    @property
    def base(self) -> np.ndarray:
        """Base station, (2,), or (B, 2) per env (a copy)."""
        return self._base[0].copy() if not self._base_b else self._base.copy()

    @base.setter
    def base(self, c: ArrayLike) -> None:
        self._base, self._base_b = _points(c, "base")

    def set_limits(self, d_min: ArrayLike, d_max: ArrayLike) -> None:
        """Set the comfort band: scalars, or per link slot (m,) or (B, m), 0 < d_min < d_max."""
        lo = _finite_array(d_min, "d_min")
        hi = _finite_array(d_max, "d_max")
        m = self._links.shape[-2]
        for a, name in ((lo, "d_min"), (hi, "d_max")):
            if a.ndim > 2 or (a.ndim and a.shape[-1] != m):
                raise InvalidInput(f"{name}: expected a scalar, ({m},) or (B, {m}), got "
                                   f"{a.shape}")
        if (lo <= 0).any() or (np.broadcast_to(lo, np.broadcast_shapes(lo.shape, hi.shape))
                               >= hi).any():
            raise TaskDefinitionError("d_min, d_max: expected 0 < d_min < d_max")
        self._lo, self._hi = lo.copy(), hi.copy()

    @property
    def d_min(self) -> np.ndarray:
        """Inner radius of the comfort band (scalar or per slot)."""
        return self._lo.copy()

    @property
    def d_max(self) -> np.ndarray:
        """Outer radius of the comfort band (scalar or per slot)."""
        return self._hi.copy()

    # ------------------------------------------------------------------ batch preparation
    def _limits_b(self, lim, B, m, name):
        if lim.ndim == 2 and lim.shape[0] != B:
            raise InvalidInput(f"{name}: per-env limits for {lim.shape[0]} envs, but the batch "
                               f"has B = {B}")
        return np.broadcast_to(lim, (B, m))

    def _prepare_b(self, p, alive, shared):
        B, n = p.shape[:2]
        lk = self._links
        if lk.ndim == 3 and lk.shape[0] != B:
            raise InvalidInput(f"links: per-env links for {lk.shape[0]} envs, but the batch has "
                               f"B = {B}")
        if self._base_b and self._base.shape[0] != B:
            raise InvalidInput(f"base: {self._base.shape[0]} per-env points (B, 2), but the batch "
                               f"has B = {B}")
        lk = np.broadcast_to(lk, (B,) + lk.shape[-2:])
        m = lk.shape[1]
        if int(lk.max(initial=NONE)) >= n:
            raise InvalidInput(f"links: robot index {int(lk.max())} out of range for n = {n} "
                               f"robots")
        h, t = lk[..., 0], lk[..., 1]
        envs = np.arange(B)[:, None]
        hc, tc = np.maximum(h, 0), np.maximum(t, 0)
        robot_t = t >= 0
        exists = (h >= 0) & alive[envs, hc] & np.where(robot_t, alive[envs, tc], True)
        z = p[..., 0] + 1j * p[..., 1]
        bz = self._base[:, 0] + 1j * self._base[:, 1]
        zt = np.where(robot_t, z[envs, tc], np.broadcast_to(bz[:, None], (B, m)))
        r = np.where(exists, z[envs, hc] - zt, 0.0)
        dist = np.abs(r)
        lo = self._limits_b(self._lo, B, m, "d_min")
        hi = self._limits_b(self._hi, B, m, "d_max")
        near, far = dist <= lo, dist >= hi
        rows = exists & (near | far)
        s = _ChainState()
        s.B, s.n, s.m, s.alive = B, n, m, alive
        s.head, s.tail, s.tail_robot = hc, tc, robot_t & exists
        s.ctrl = robot_t & rows & (not self.owned)
        s.rows, s.dist = rows, dist
        u = np.zeros((B, m), dtype=np.complex128)
        pos = rows & (dist > 0)
        np.divide(r, dist, out=u, where=pos)
        s.u = u
        s.sig = np.where(rows, dist, 0.0)
        s.sd = np.where(rows & near, lo, np.where(rows & far, hi, 0.0))
        # Gram matrix J J^T of the slots: rows a, b share the head/tail columns they act on
        ha, hb = hc[:, :, None], hc[:, None, :]
        ta, tb = tc[:, :, None], tc[:, None, :]
        ca, cb = s.ctrl[:, :, None], s.ctrl[:, None, :]
        S = ((ha == hb).astype(np.float64) - ((ha == tb) & cb) - ((ta == hb) & ca)
             + ((ta == tb) & ca & cb))
        ua, ub = u[:, :, None], u[:, None, :]
        G = S * (ua.real * ub.real + ua.imag * ub.imag)
        ii = np.arange(m)
        diag = G[:, ii, ii].copy()
        G_off = G.copy()
        G_off[:, ii, ii] = 0.0
        if not G_off.any():  # orthogonal rows: the closed, row-wise pseudo-inverse
            s.U = None
            s.inv = np.where(rows, self._inv_sq_b(diag), 0.0)
        else:  # coupled rows: eigenvectors of the (m, m) Gram matrix, damped eigenvalues
            w, U = np.linalg.eigh(G)
            s.U = U
            s.inv = self._inv_sq_b(np.maximum(w, 0.0))
        return s

    # J^T y and J v on the batch state (y (B, m) row values; v (B, n) complex)
    def _jt(self, s, y):
        c = y * s.u
        B, n = s.B, s.n
        idx = (np.arange(B)[:, None] * n + s.head).ravel()
        out = np.bincount(idx, weights=c.real.ravel(), minlength=B * n) + 1j * np.bincount(
            idx, weights=c.imag.ravel(), minlength=B * n)
        if s.ctrl.any():
            cc = np.where(s.ctrl, c, 0.0)
            idx = (np.arange(B)[:, None] * n + s.tail).ravel()
            out -= np.bincount(idx, weights=cc.real.ravel(), minlength=B * n) + 1j * np.bincount(
                idx, weights=cc.imag.ravel(), minlength=B * n)
        return out.reshape(B, n)

    def _jv(self, s, vz):
        envs = np.arange(s.B)[:, None]
        d = vz[envs, s.head] - np.where(s.ctrl, vz[envs, s.tail], 0.0)
        return s.u.real * d.real + s.u.imag * d.imag

    def _solve(self, s, x):
        """(J J^T)^+ x, damped, on the active rows (x (B, m))."""
        x = np.where(s.rows, x, 0.0)
        if s.U is None:
            return x * s.inv
        y = np.einsum("bji,bj->bi", s.U, x) * s.inv
        return np.where(s.rows, np.einsum("bij,bj->bi", s.U, y), 0.0)

    def _m_b(self, s):
        return s.m

    def _rows_b(self, s):
        return s.rows

    def _value_b(self, s):
        return s.sig.copy()

    def _sigma_d_b(self, sigma_d, s):
        if sigma_d is None:
            return s.sd
        sd = as_batch_vector(sigma_d, s.B, s.m, "sigma_d", allow_scalar=True)
        return np.where(s.rows, sd, 0.0)

    def _pinv_b(self, s, x):
        v = self._jt(s, self._solve(s, x))
        return np.stack([v.real, v.imag], axis=-1)

    def _null_b(self, s, v):
        vz = v[..., 0] + 1j * v[..., 1]
        if not s.rows.any():
            return np.array(v, dtype=np.float64)
        out = vz - self._jt(s, self._solve(s, self._jv(s, vz)))
        out = np.where(s.alive, out, vz)
        return np.stack([out.real, out.imag], axis=-1)

    def _active_vehicles_b(self, s, e, tolerance):
        on = (np.abs(e) > tolerance) & s.rows
        B, n = s.B, s.n
        hit = np.zeros(B * n, dtype=bool)
        hit[(np.arange(B)[:, None] * n + s.head)[on]] = True
        ctrl = on & s.ctrl
        hit[(np.arange(B)[:, None] * n + s.tail)[ctrl]] = True
        return hit.reshape(B, n) & s.alive

    # ------------------------------------------------------------------ single path (B = 1)
    def _single_check(self):
        if self._links.ndim == 3:
            raise InvalidInput(f"links: per-env links for B = {self._links.shape[0]} envs apply "
                               f"to a batch p (B, n, 2) only; set an (L,) chain or (m, 2) links "
                               f"for a single configuration")
        if self._base_b:
            raise InvalidInput(f"base: {self._base.shape[0]} per-env points (B, 2) apply to a "
                               f"batch p (B, n, 2) only")
        for lim, name in ((self._lo, "d_min"), (self._hi, "d_max")):
            if lim.ndim == 2:
                raise InvalidInput(f"{name}: per-env limits apply to a batch p (B, n, 2) only")

    def _prepare(self, p):
        self._single_check()
        return self._prepare_b(p[None], np.ones((1, p.shape[0]), dtype=bool), {})

    @staticmethod
    def _n(s):
        return s.n

    def _value(self, s):
        return s.sig[0].copy()

    def _sigma_d(self, sigma_d, m, s):
        if sigma_d is None:
            return s.sd[0]
        return np.where(s.rows[0], as_vector(sigma_d, m, "sigma_d", allow_scalar=True), 0.0)

    def _pinv(self, s, x):
        return self._pinv_b(s, np.asarray(x, dtype=np.float64)[None])[0]

    def _null(self, s, v):
        return self._null_b(s, np.asarray(v, dtype=np.float64)[None])[0]

    def _active_vehicles(self, s, e, tolerance):
        return self._active_vehicles_b(s, np.asarray(e)[None], tolerance)[0]

    def _entries(self, s, exact):
        """(row, robot, +-1) of every nonzero 2-block of the single state's Jacobian."""
        rows = np.flatnonzero(s.rows[0] & (s.u[0] != 0))
        r, c, sign = [rows], [s.head[0, rows]], [np.ones(rows.size)]
        tails = s.tail_robot[0, rows] if exact else s.ctrl[0, rows]
        tr = rows[tails]
        r.append(tr)
        c.append(s.tail[0, tr])
        sign.append(-np.ones(tr.size))
        return np.concatenate(r), np.concatenate(c), np.concatenate(sign)

    def _coo(self, s, exact):
        r, c, sign = self._entries(s, exact)
        u = s.u[0, r]
        vals = np.stack([sign * u.real, sign * u.imag], axis=1).reshape(-1)
        return np.repeat(r, 2), np.stack([2 * c, 2 * c + 1], axis=1).reshape(-1), vals, s.m

    def _dense(self, s, exact):
        J = np.zeros((s.m, 2 * s.n))
        r, c, vals, _ = self._coo(s, exact)
        np.add.at(J, (r, c), vals)
        return J

    def _jacobian(self, s):
        return self._dense(s, False)

    def full_jacobian(self, p: ArrayLike) -> np.ndarray:
        r"""Exact (m, 2n) derivative of :meth:`value`.

        With ``owned=True`` it adds the tails' :math:`-\hat r^T` blocks that :meth:`jacobian`
        (the matrix NSB inverts) leaves out; otherwise it equals :meth:`jacobian`.
        """
        return self._dense(self._prepare(as_positions(p)), True)

    def __repr__(self) -> str:
        return (f"ChainConnection(links={self._links.shape}, owned={self.owned}, "
                f"d_min={self._lo.tolist()}, d_max={self._hi.tolist()}, gain={self._gain!r})")


# ------------------------------------------------------------------------------------------------
# dynamic priorities (5.2.3)
# ------------------------------------------------------------------------------------------------
def dynamic_priorities(chain: ArrayLike, agent_antenna: ArrayLike, agent: int | None = None,
                       order: str = "thesis") -> dict | list[dict]:
    """Per-antenna task stacks of 5.2.3, highest priority first, as plain data.

    ``order="thesis"`` (5.2.3 as printed): for the antenna at chain position j (k_0 the base)
    ``(OBSTACLES, None)``, ``(NEXT, k_j+1)``, ``(PREVIOUS, k_j-1)`` (``BASE`` for k_1); the last
    antenna k_n: obstacles, previous. The antenna closest to the agent (``agent_antenna``, e.g.
    :func:`virtual_chain`'s) puts ``(KEEP_AGENT, agent)`` at priority 2 and shifts the others
    down. With ``agent`` (the agent's robot index) the agent's own stack is included too:
    ``(OBSTACLES, None)``, ``(COMFORT, agent_antenna)`` (stay in its closest antenna's comfort
    zone; the link task is off inside the band, so this is the thesis' switch "near the comfort
    limit"), ``(GOAL, None)``.

    ``order="anchored"``: obstacles, previous, then keep-agent and next. Why: 5.2.4 argues that the
    chain never breaks because a velocity leaving the previous antenna's comfort zone "is
    projected into the null space" of the connection task, which needs PREVIOUS *above* the
    tasks that pull the antenna away. With the printed order nothing holds k_1 to the base once
    the agent pulls: in a test mission (tests/test_manet_controllers.py) the antennas follow
    the agent and the base-agent bridge (5.15) breaks; with the anchored order it holds and the
    agent stretches the antennas into a line and stops, as the thesis reports.

    Thresholds (a scenario choice, not in the thesis). With the same d_max on every link the
    pull rows (KEEP_AGENT, NEXT) act only beyond d_max, where the pulled node is itself held back
    to exactly d_max: the error is 0 and the chain never moves ("stop and wait" forever). Give
    the pull rows a smaller d_max (per slot, e.g. 12 m against 16 m; see ``kinds`` of
    :func:`priority_links`) so an antenna follows before its neighbour reaches the limit.

    Args:
        chain: (L,) or (B, L) robot indices k_1..k_L, NONE-padded at the end.
        agent_antenna: robot index (or one per env (B,)) of the antenna closest to the agent,
            NONE for none.
        agent: the agent's robot index, or None (then KEEP_AGENT's other is None and the agent has
            no entry).
        order: ``"thesis"`` or ``"anchored"`` (see above).

    Returns:
        ``{robot: [(kind, other), ...]}`` in chain order (then the agent), or a list of one such
        dict per env for a (B, L) chain. Turn it into task stacks with :func:`priority_links`.
    """
    if order not in ORDERS:
        raise InvalidInput(f"order: expected one of {ORDERS}, got {order!r}")
    c = _int_array(chain, "chain")
    batch = c.ndim == 2
    c = c if batch else c[None]
    if c.ndim != 2 or c.shape[1] < 1:
        raise InvalidInput(f"chain: expected (L,) or (B, L) robot indices, got {np.shape(chain)}")
    _check_chain(c, "chain")
    B = c.shape[0]
    aa = _int_array(agent_antenna, "agent_antenna")
    if aa.shape not in ((), (B,)) or (aa < NONE).any():
        raise InvalidInput(f"agent_antenna: expected a robot index or one per env ({B},), NONE "
                           f"for none")
    aa = np.broadcast_to(aa, (B,))
    if agent is not None:
        g = _int_array(agent, "agent")
        if g.shape != () or g < 0:
            raise InvalidInput(f"agent: expected one robot index >= 0, got {agent!r}")
        agent = int(g)
        if (c == agent).any():
            raise InvalidInput("agent: the agent is also in the chain")
    out = []
    for b in range(B):
        k = [int(x) for x in c[b] if x >= 0]
        closest = int(aa[b])
        if closest >= 0 and closest not in k:
            raise InvalidInput(f"agent_antenna: antenna {closest} is not in env {b}'s chain")
        stacks = {}
        for j, a in enumerate(k):
            prev = (PREVIOUS, k[j - 1] if j else BASE)
            st: list[tuple[str, int | None]] = \
                [(OBSTACLES, None)] + ([prev] if order == "anchored" else [])
            if a == closest:
                st.append((KEEP_AGENT, agent))
            if j + 1 < len(k):
                st.append((NEXT, k[j + 1]))
            stacks[a] = st + ([prev] if order == "thesis" else [])
        if agent is not None:
            st = [(OBSTACLES, None)]
            if closest >= 0:
                st.append((COMFORT, closest))
            st.append((GOAL, None))
            stacks[agent] = st
        out.append(stacks)
    return out if batch else out[0]


def priority_links(priorities: dict | Sequence[dict], n: int, levels: int = 3, kinds: bool = False
                   ) -> list[np.ndarray] | tuple[list[np.ndarray], list[np.ndarray]]:
    """Link tables of the link tasks of :func:`dynamic_priorities`, one per priority level.

    Every stack starts with OBSTACLES; its link tasks (NEXT, PREVIOUS, KEEP_AGENT, COMFORT) are
    numbered by their place after it: level 0 is priority 2, level 1 priority 3, ... Level l's
    table has one slot per robot, ``(i, other)`` in slot i if robot i's stack has a link task at
    priority l + 2, else ``(NONE, NONE)``. A GOAL entry (the agent's last) ends a stack.

    The per-antenna stacks then become one team stack: ``[obstacle task, ChainConnection(links=
    L_0, owned=True), ChainConnection(links=L_1, owned=True), ..., the agent's goal task]``.
    Owned rows act on their own robot only, so every level is block diagonal over the robots and
    the team composition (3.7) gives each robot exactly what its own stack would (a robot without a
    row at a level passes through it unchanged).

    Args:
        priorities: one dict of :func:`dynamic_priorities`, or a list of them (one per env).
        n: number of robot slots (rows of each table).
        levels: number of link levels returned (3 covers every stack of 5.2.3).
        kinds: also return, per level, the kind of each slot's row ((n,) or (B, n) str arrays,
            ``""`` where there is none), e.g. to give the pull rows their own d_max.

    Returns:
        a list of ``levels`` arrays, (n, 2) for one dict or (B, n, 2) for a list; with
        ``kinds``, the pair (that list, the list of kind arrays).
    """
    batch = isinstance(priorities, (list, tuple))
    envs: list = list(priorities) if batch else [priorities]
    if not envs or not all(isinstance(d, dict) for d in envs):
        raise InvalidInput("priorities: expected a dict of dynamic_priorities or a list of them")
    n = int(n)
    out = np.full((levels, len(envs), n, 2), NONE, dtype=np.int64)
    what = np.full((levels, len(envs), n), "", dtype=f"<U{max(map(len, _LINK_KINDS))}")
    for b, stacks in enumerate(envs):
        for robot, st in stacks.items():
            if not 0 <= robot < n:
                raise InvalidInput(f"priorities: robot {robot} out of range for n = {n}")
            lvl = 0
            for kind, other in st:
                if kind == OBSTACLES:
                    continue
                if kind == GOAL:
                    break
                if kind not in _LINK_KINDS:
                    raise InvalidInput(f"priorities: unknown task kind {kind!r}")
                if other is None:
                    raise InvalidInput(f"priorities: robot {robot}'s {kind!r} task has no other "
                                       f"end (pass agent= to dynamic_priorities)")
                if lvl >= levels:
                    raise InvalidInput(f"priorities: robot {robot} has more than {levels} link "
                                       f"levels; raise levels")
                out[lvl, b, robot] = (robot, other)
                what[lvl, b, robot] = kind
                lvl += 1
    tables = [out[lv] if batch else out[lv, 0] for lv in range(levels)]
    for t in tables:
        _links_array(t, "priorities")
    if kinds:
        return tables, [what[lv] if batch else what[lv, 0] for lv in range(levels)]
    return tables
