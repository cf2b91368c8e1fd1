"""MANET controllers (thesis 5.2): chain connection task, communication graph, virtual chain.

Jacobians against finite differences on both sides of the comfort band, pseudo-inverses against
dense references, batches (dead robots, per-env chains and bases) against the single calls to
1e-12, the composition on small examples, reachability against the literal matrix powers of
(5.13), the virtual chain of 5.2.4, the dynamic priorities of 5.2.3 and bad inputs.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import FEW, PROPS, dense_null, dense_pinv, fd_jacobian, min_nonzero_sv
from hypothesis import given
from hypothesis import strategies as st

from nsb_gym.controllers import (
    Circle,
    InvalidInput,
    NSBError,
    ObstacleAvoidance,
    TaskDefinitionError,
    combine,
    compose,
    compose_terms,
)
from nsb_gym.controllers.manet import (
    BASE,
    COMFORT,
    GOAL,
    KEEP_AGENT,
    NEXT,
    NONE,
    OBSTACLES,
    PREVIOUS,
    ChainConnection,
    agent_link,
    bridge,
    chain_links,
    comfort_zone,
    dynamic_priorities,
    hops_from,
    link_graph,
    link_limits,
    priority_links,
    transmission_range,
    virtual_chain,
)

SEEDS = st.integers(0, 2**32 - 1)


def close(got, ref, what=""):
    ref = np.asarray(ref, dtype=np.float64)
    atol = 1e-12 * max(1.0, float(np.abs(ref).max(initial=0.0)))
    np.testing.assert_allclose(got, ref, rtol=0, atol=atol, err_msg=what)


def link_distances(p, links, base):
    """Distances of the existing links of a single (m, 2) table (nan for missing ones)."""
    out = np.full(len(links), np.nan)
    for a, (h, t) in enumerate(links):
        if h >= 0:
            q = base if t == BASE else p[t]
            out[a] = np.linalg.norm(p[h] - q)
    return out


def band_between(d, rng, margin):
    """(d_min, d_max) with every distance of ``d`` more than ``margin`` from both edges, the edges
    in gaps of the sorted distances, so that rows fall below, inside and above the band."""
    fin = d[np.isfinite(d)]
    cuts = np.sort(np.concatenate([[0.0], fin, [2 * fin.max() + 1]]))
    gaps = [(a, b) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b - a > 6 * margin]
    i, j = sorted(rng.integers(0, len(gaps), 2))
    if i == j:
        a, b = gaps[i]
        return a + (b - a) / 3, a + 2 * (b - a) / 3
    return sum(gaps[i]) / 2, sum(gaps[j]) / 2


# ------------------------------------------------------------------------------------------------
# 1. the task on one configuration: value (5.17-5.18), Jacobian (exact, FD), pseudo-inverse
# ------------------------------------------------------------------------------------------------
@PROPS
@given(seed=SEEDS, n=st.integers(1, 8), scale=st.floats(1.0, 30.0), owned=st.booleans(),
       side=st.sampled_from([PREVIOUS, NEXT]), restrict=st.booleans())
def test_jacobian_matches_finite_differences(seed, n, scale, owned, side, restrict):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (n, 2))
    base = rng.uniform(-scale, scale, 2)
    chain = rng.permutation(n)[: rng.integers(1, n + 1)]
    antenna = int(rng.choice(chain)) if restrict else None
    links = chain_links(chain, side, antenna)
    d = link_distances(p, links, base)
    if not np.isfinite(d).any() or np.nanmin(d) < 1e-3 * scale:
        return
    lo, hi = band_between(d, rng, 1e-4 * scale)
    task = ChainConnection(chain, side=side, antenna=antenna, base=base, d_min=lo, d_max=hi,
                           owned=owned)
    np.testing.assert_array_equal(task.links, links)
    sig = task.value(p)
    m = links.shape[0]
    assert sig.shape == (m,)
    out = (d <= lo) | (d >= hi)
    np.testing.assert_allclose(sig, np.where(out, d, 0.0), rtol=1e-14)   # (5.17)
    sd = np.where(d <= lo, lo, np.where(d >= hi, hi, 0.0))
    np.testing.assert_allclose(task.error(p, None), np.where(out, sd - d, 0.0),
                               rtol=1e-12, atol=1e-12 * scale)          # (5.18)
    Jfd = fd_jacobian(task.value, p, h=1e-6 * scale)
    full = task.full_jacobian(p)
    np.testing.assert_allclose(full, Jfd, rtol=1e-6, atol=1e-6)
    J = task.jacobian(p)
    assert J.shape == (m, 2 * n)
    if not owned:
        np.testing.assert_array_equal(J, full)
    else:  # the head's block only
        for a, (h, _) in enumerate(links):
            mask = np.zeros(2 * n, bool)
            if h >= 0:
                mask[2 * h:2 * h + 2] = True
            np.testing.assert_array_equal(J[a, ~mask], 0.0)
            np.testing.assert_array_equal(J[a, mask], full[a, mask])
    # inside the band and for missing links the row is zero; outside it is a unit row
    norms = np.linalg.norm(J, axis=1)
    np.testing.assert_array_equal(norms[~out], 0.0)
    # the coo entries are the dense Jacobians
    for exact, ref in ((True, full), (False, J)):
        r, c, v, mm = task.jacobian_entries(p, exact=exact)
        dense = np.zeros((mm, 2 * n))
        np.add.at(dense, (r, c), v)
        np.testing.assert_array_equal(dense, ref)


def test_jacobian_is_unit_row_not_thesis_r_transpose():
    # erratum: the thesis prints J = r^T; the derivative of |r| is r^T / |r|
    p = np.array([[30.0, 40.0]])
    task = ChainConnection([0], d_min=6.0, d_max=16.0)
    J = task.jacobian(p)
    np.testing.assert_allclose(J, [[0.6, 0.8]], atol=1e-15)
    np.testing.assert_allclose(fd_jacobian(task.value, p), J, atol=1e-8)
    assert not np.allclose(fd_jacobian(task.value, p), [[30.0, 40.0]])
    # a robot on the base: no direction, a zero (damped) row, finite output
    p0 = np.zeros((1, 2))
    assert task.value(p0)[0] == 0.0 and task.error(p0, None)[0] == 6.0
    np.testing.assert_array_equal(task.velocity(p0, None), 0.0)
    np.testing.assert_array_equal(task.null_project(p0, np.ones((1, 2))), 1.0)


@PROPS
@given(seed=SEEDS, n=st.integers(1, 8), scale=st.floats(1.0, 30.0), owned=st.booleans(),
       gain=st.sampled_from(["scalar", "matrix"]), dot=st.booleans())
def test_velocity_and_projection_are_the_exact_pseudo_inverse(seed, n, scale, owned, gain, dot):
    # chains whose consecutive links share robots: coupled rows in the centralized task
    rng = np.random.default_rng(seed)
    p = rng.uniform(-scale, scale, (n, 2))
    base = rng.uniform(-scale, scale, 2)
    chain = rng.permutation(n)
    d = link_distances(p, chain_links(chain), base)
    lo, hi = band_between(d, rng, 1e-6 * scale)
    m = n
    G = np.diag(rng.uniform(0.5, 2.0, m)) if gain == "matrix" else float(rng.uniform(0.5, 2))
    task = ChainConnection(chain, base=base, d_min=lo, d_max=hi, owned=owned, gain=G)
    J = task.jacobian(p)
    if min_nonzero_sv(J) <= 2 * task.damping_eps:
        return
    active = np.linalg.norm(J, axis=1) > 0
    sdd = rng.normal(size=m) if dot else None
    x = (G @ task.error(p, None) if gain == "matrix" else G * task.error(p, None))
    if dot:
        x = x + np.where(active, sdd, 0.0)  # sigma_d_dot of a switched-off row does nothing
    v_ref = dense_pinv(J) @ x
    close(task.velocity(p, None, sdd).ravel(), v_ref, "velocity")
    w = rng.normal(size=(n, 2))
    close(task.null_project(p, w).ravel(), dense_null(J) @ w.ravel(), "null_project")
    # the projected velocity does not move the active links to first order
    np.testing.assert_allclose(J @ task.null_project(p, w).ravel(), 0.0, atol=1e-10)


def test_explicit_sigma_d_applies_to_active_rows_only():
    p = np.array([[10.0, 0.0], [40.0, 0.0]])
    task = ChainConnection([0, 1], d_min=6.0, d_max=16.0)
    np.testing.assert_allclose(task.error(p, None), [0.0, -14.0])
    np.testing.assert_allclose(task.error(p, 20.0), [0.0, -10.0])
    np.testing.assert_allclose(task.error(p, [3.0, 25.0]), [0.0, -5.0])


# ------------------------------------------------------------------------------------------------
# 2. batches: dead robots, per-env chains and bases, against the single calls
# ------------------------------------------------------------------------------------------------
def compress(links, alive):
    """Env links (m, 2) renumbered for p[alive]; links with a lost end become missing."""
    new = np.cumsum(alive) - 1
    out = np.full_like(links, NONE)
    for a, (h, t) in enumerate(links):
        if h < 0 or not alive[h] or (t >= 0 and not alive[t]):
            continue
        out[a] = (new[h], BASE if t == BASE else new[t])
    return out


def random_chains(rng, B, n, L):
    c = np.full((B, L), NONE)
    for b in range(B):
        k = rng.integers(0, min(n, L) + 1)
        c[b, :k] = rng.permutation(n)[:k]
    return c


def batch_setup(rng, B, n, scale):
    p = rng.uniform(-scale, scale, (B, n, 2))
    alive = rng.random((B, n)) < 0.75
    alive[0] = True
    if B > 1:
        alive[1] = False
    if n > 1 and rng.random() < 0.3:
        p[0, 1] = p[0, 0]  # coincident robots: a zero row
    garbage = 1e3 * scale * rng.normal(size=(B, n, 2))
    return np.where(alive[:, :, None], p, garbage), alive


@PROPS
@given(seed=SEEDS, B=st.integers(1, 5), n=st.integers(1, 7), scale=st.floats(2.0, 30.0),
       owned=st.booleans(), side=st.sampled_from([PREVIOUS, NEXT]), restrict=st.booleans(),
       per_env_base=st.booleans(), sd_form=st.sampled_from(["none", "scalar", "per_env"]),
       dot=st.booleans(), per_slot=st.booleans())
def test_batch_matches_single(seed, B, n, scale, owned, side, restrict, per_env_base, sd_form,
                              dot, per_slot):
    rng = np.random.default_rng(seed)
    p, alive = batch_setup(rng, B, n, scale)
    L = int(rng.integers(1, n + 2))
    chains = random_chains(rng, B, n, L)
    base = rng.uniform(-scale, scale, (B, 2)) if per_env_base else rng.uniform(-scale, scale, 2)
    antenna = int(rng.integers(n)) if restrict else None
    m = 1 if restrict else L
    if per_slot:
        lo = rng.uniform(0.1, 0.6, (B, m)) * scale
        hi = lo + rng.uniform(0.1, 0.8, (B, m)) * scale
    else:
        lo, hi = 0.4 * scale, 1.1 * scale
    task = ChainConnection(chains, side=side, antenna=antenna, base=base, d_min=lo, d_max=hi,
                           owned=owned)
    sd = {"none": None, "scalar": 0.7 * scale,
          "per_env": rng.uniform(0.1, 2.0, (B, m)) * scale}[sd_form]
    sdd = rng.normal(size=(B, m)) if dot else None
    v = rng.normal(size=(B, n, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        val = task.value(p, alive=alive)
        err = task.error(p, sd, alive=alive)
        vel = task.velocity(p, sd, sdd, alive=alive)
        nv = task.null_project(p, v, alive=alive)
    assert val.shape == err.shape == (B, m) and vel.shape == nv.shape == (B, n, 2)
    for arr in (val, err, vel, nv):
        assert np.isfinite(arr).all()
    assert np.all(vel[~alive] == 0.0)
    assert np.array_equal(nv[~alive], v[~alive])
    assert np.all(val[1:2] == 0.0) and np.all(vel[1:2] == 0.0)  # env 1 has no robot
    for b in range(B):
        a = alive[b]
        if not a.any():
            continue
        lk = compress(task.links[b], a)
        bb = base[b] if per_env_base else base
        single = ChainConnection(links=lk, base=bb, d_min=lo[b] if per_slot else lo,
                                 d_max=hi[b] if per_slot else hi, owned=owned)
        pb = p[b][a]
        sdb = sd[b] if sd_form == "per_env" else sd
        sddb = None if sdd is None else sdd[b]
        close(val[b], single.value(pb), f"value env {b}")
        close(err[b], single.error(pb, sdb), f"error env {b}")
        close(vel[b][a], single.velocity(pb, sdb, sddb), f"velocity env {b}")
        close(nv[b][a], single.null_project(pb, v[b][a]), f"null_project env {b}")
    # compositions: a chain level under a circle and over obstacle avoidance, env by env
    circ = Circle(center=rng.uniform(-scale, scale, 2))
    obst = ObstacleAvoidance(points=rng.uniform(-scale, scale, (2, 2)), safe_distance=0.2 * scale)
    stack = [(obst, None), (task, sd), (circ, 0.5 * scale**2)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = compose(p, stack, alive=alive)
        terms = compose_terms(p, stack, alive=alive)
    close(terms.velocity, out)
    assert np.all(out[~alive] == 0.0)
    for b in range(B):
        a = alive[b]
        if not a.any():
            continue
        lk = compress(task.links[b], a)
        single = ChainConnection(links=lk, base=base[b] if per_env_base else base,
                                 d_min=lo[b] if per_slot else lo,
                                 d_max=hi[b] if per_slot else hi, owned=owned)
        sdb = sd[b] if sd_form == "per_env" else sd
        ref = compose(p[b][a], [(obst, None), (single, sdb), (circ, 0.5 * scale**2)])
        close(out[b][a], ref, f"compose env {b}")


@FEW
@given(seed=SEEDS, B=st.integers(1, 4), n=st.integers(2, 6), method=st.sampled_from(
    ["nsb", "layered", "motor_schema"]))
def test_baselines_accept_the_task(seed, B, n, method):
    rng = np.random.default_rng(seed)
    p, alive = batch_setup(rng, B, n, 20.0)
    task = ChainConnection(random_chains(rng, B, n, n), d_min=6.0, d_max=16.0)
    out = combine(p, [(task, None)], method, alive=alive)
    assert out.shape == (B, n, 2) and np.isfinite(out).all() and np.all(out[~alive] == 0.0)
    for b in range(B):
        a = alive[b]
        if a.any():
            single = ChainConnection(links=compress(task.links[b], a), d_min=6.0, d_max=16.0)
            close(out[b][a], combine(p[b][a], [(single, None)], method), f"{method} env {b}")


# ------------------------------------------------------------------------------------------------
# 3. behaviour in the composition
# ------------------------------------------------------------------------------------------------
def run(p, stack, steps=600, dt=0.05, vmax=None):
    for _ in range(steps):
        v = compose(p, stack)
        if vmax is not None:
            s = np.linalg.norm(v, axis=1, keepdims=True)
            v = v * np.minimum(1.0, vmax / np.maximum(s, 1e-300))
        p = p + dt * v
    return p


@pytest.mark.parametrize("owned", [False, True])
def test_two_antennas_too_far_apart_are_pulled_to_d_max(owned):
    # base at 0, antenna 0 at 12 m (inside the band), antenna 1 at 40 m from it (too far)
    p = np.array([[12.0, 0.0], [40.0, 0.0]])
    task = ChainConnection([0, 1], d_min=6.0, d_max=16.0, owned=owned)
    np.testing.assert_allclose(task.value(p), [0.0, 28.0])
    v = task.velocity(p, None)
    if owned:  # antenna 1 keeps its previous antenna: it alone moves, toward antenna 0
        np.testing.assert_allclose(v, [[0.0, 0.0], [-12.0, 0.0]])
    else:  # the link moves both ends, half each
        np.testing.assert_allclose(v, [[6.0, 0.0], [-6.0, 0.0]])
    q = run(p, [(task, None)])
    d = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], q]), axis=0), axis=1)
    assert np.all(d <= 16.0 + 1e-6) and np.all(d >= 6.0)
    assert abs(d[1] - 16.0) < 1e-6  # the far link ends on the edge of the band it crossed
    if owned:
        np.testing.assert_array_equal(q[0], p[0])
    else:  # antenna 0 was dragged out to the base's d_max too
        np.testing.assert_allclose(d, [16.0, 16.0], atol=1e-6)


def test_too_close_antennas_are_pushed_to_d_min_and_lower_tasks_keep_the_null_space():
    p = np.array([[10.0, 0.0], [12.0, 0.0]])
    task = ChainConnection([0, 1], d_min=6.0, d_max=16.0)
    # a lower-priority task pulling antenna 1 sideways: allowed, it does not change the links
    q = run(p, [(task, None), (Circle(center=(11.0, 0.0)), 0.5 * 4.0**2)], steps=800)
    d = np.linalg.norm(np.diff(np.vstack([[0.0, 0.0], q]), axis=0), axis=1)
    assert np.all(d >= 6.0 - 1e-6) and np.all(d <= 16.0 + 1e-6)
    assert abs(d[1] - 6.0) < 1e-6


def test_team_stack_of_priority_levels_equals_the_per_antenna_stacks():
    # 5.2.3 as one team stack (owned rows are block diagonal over robots) and as each antenna's
    # own stack composed separately: the same velocity for every robot
    rng = np.random.default_rng(3)
    n_ant, agent = 5, 5
    p = np.vstack([np.c_[np.arange(1, 6) * 14.0, rng.normal(0, 3, 5)], [[85.0, 5.0]]])
    chain = np.array([0, 1, 2, 3, 4])
    closest = 3
    pr = dynamic_priorities(chain, closest, agent=agent)
    obst = ObstacleAvoidance(points=[[30.0, 8.0]], safe_distance=5.0, robot_safe_distance=4.0)
    levels = priority_links(pr, n_ant + 1)
    team = [(obst, None)] + [(ChainConnection(links=lk, owned=True), None) for lk in levels]
    v_team = compose(p, team)
    for robot, st_ in pr.items():
        stack = [(obst, None)]
        for kind, other in st_[1:]:
            if kind == GOAL:
                continue
            head_tail = [[robot, other]]
            stack.append((ChainConnection(links=head_tail, owned=True), None))
        v_own = compose(p, stack)
        close(v_team[robot], v_own[robot], f"robot {robot}")
    # the same stacks from chain_links / agent_link constructors
    a = 2
    own = [(obst, None), (ChainConnection(chain, side=NEXT, antenna=a, owned=True), None),
           (ChainConnection(chain, side=PREVIOUS, antenna=a, owned=True), None)]
    close(v_team[a], compose(p, own)[a])
    own = [(obst, None), (ChainConnection(links=agent_link(closest, agent), owned=True), None),
           (ChainConnection(chain, side=NEXT, antenna=closest, owned=True), None),
           (ChainConnection(chain, side=PREVIOUS, antenna=closest, owned=True), None)]
    close(v_team[closest], compose(p, own)[closest])
    # the agent's own comfort link (head = agent) is its level-0 row
    lk = agent_link(closest, agent, holder="agent")
    np.testing.assert_array_equal(levels[0][agent], lk[0])


def mission(order, pull, steps):
    """A small 5.2 mission: the base at 0, 3 antennas, an agent robot (slot 3) driving to
    x = 150 m. Each step: the virtual chain re-forms, the priorities follow, the team stack is
    composed with the agent's goal below it, speeds saturate (1.5 / 1 m/s), T = 0.3 s. Returns
    (the final positions, the number of steps without a base-agent bridge (5.15))."""
    n_ant, agent = 3, 3
    rmax, dmin, dmax = 24.0, 6.0, 16.0
    p = np.array([[8.0, 2.0], [14.0, -4.0], [3.0, 10.0], [10.0, 10.0]])
    goal = np.array([150.0, 0.0])
    obst = ObstacleAvoidance(safe_distance=dmin, avoid_robots=True)
    vmax = np.array([[1.5]] * n_ant + [[1.0]])
    chain, broken = None, 0
    for _ in range(steps):
        vc = virtual_chain((0.0, 0.0), p[:n_ant], p[agent], rmax, previous=chain)
        chain = vc.chain
        pr = dynamic_priorities(chain, vc.agent_antenna, agent=agent, order=order)
        tables, kinds = priority_links(pr, n_ant + 1, kinds=True)
        stack = [(obst, None)]
        for lk, kd in zip(tables, kinds, strict=True):
            hi = np.where((kd == NEXT) | (kd == KEEP_AGENT), pull, dmax)
            stack.append((ChainConnection(links=lk, d_min=dmin, d_max=hi, owned=True), None))
        v = compose(p, stack)
        g = np.zeros_like(p)
        g[agent] = 0.5 * (goal - p[agent])
        for t, _ in reversed(stack):  # the goal below every level (3.7)
            g = t.null_project(p, g)
        v = v + g
        s = np.linalg.norm(v, axis=1, keepdims=True)
        p = p + 0.3 * v * np.minimum(1.0, vmax / np.maximum(s, 1e-300))
        broken += not bridge(link_graph(np.vstack([[0.0, 0.0], p]), rmax), 0, n_ant + 1).connected
    return p, broken


def test_mission_anchored_order_stretches_the_chain_and_keeps_the_bridge():
    # previous link above the pulls, pull rows at 12 m: the antennas end in a line 16 m apart
    # and the agent stops at 4 d_max = 64 m; the bridge holds at every step
    p, broken = mission("anchored", 12.0, 450)
    assert broken == 0
    np.testing.assert_allclose(np.sort(p[:3, 0]), [16.0, 32.0, 48.0], atol=0.5)
    assert 63.0 < p[3, 0] <= 64.5


@pytest.mark.parametrize("pull, bridge_holds", [(16.0, True), (12.0, False)])
def test_mission_thesis_order_stalls_or_breaks(pull, bridge_holds):
    # the printed order of 5.2.3 (next above previous). One d_max everywhere: the agent is held
    # at exactly d_max, the pull error is 0 and nothing moves (stuck near 30 m). Pull rows at
    # 12 m: the antennas follow the agent, nothing holds k_1 to the base, the bridge breaks.
    p, broken = mission("thesis", pull, 450)
    assert (broken == 0) == bridge_holds
    if bridge_holds:
        assert p[3, 0] < 35.0


# ------------------------------------------------------------------------------------------------
# 4. communication model and reachability (5.11-5.15)
# ------------------------------------------------------------------------------------------------
def test_range_and_comfort_zone():
    assert transmission_range(1.0) == 24.0
    np.testing.assert_allclose(transmission_range([0.25, 4.0]), [12.0, 48.0])
    np.testing.assert_allclose(transmission_range(8.0, r_ref=10.0, path_loss_exponent=3.0), 20.0)
    dmin, dmax = comfort_zone(24.0)
    assert float(dmax) == pytest.approx(16.0) and float(dmin) == 6.0
    with pytest.raises(InvalidInput, match="delta:"):
        comfort_zone(24.0, delta=1.0)
    with pytest.raises(InvalidInput, match="d_min:"):
        comfort_zone(8.0, d_min=6.0)
    with pytest.raises(InvalidInput, match="power:"):
        transmission_range(-1.0)


@PROPS
@given(seed=SEEDS, B=st.integers(1, 4), N=st.integers(1, 8))
def test_link_graph_definition(seed, B, N):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-30, 30, (B, N, 2))
    r = rng.uniform(5, 30, (B, N))
    alive = rng.random((B, N)) < 0.8
    G = link_graph(p, r, alive=alive)
    for b in range(B):
        for i in range(N):
            for j in range(N):
                want = (i != j and alive[b, i] and alive[b, j]
                        and np.linalg.norm(p[b, j] - p[b, i]) <= r[b, i])
                assert G[b, i, j] == want
        np.testing.assert_array_equal(link_graph(p[b], r[b]), link_graph(p[b:b + 1], r[b])[0])
    # equal ranges: symmetric; different ranges: possibly not
    Gs = link_graph(p, 20.0)
    np.testing.assert_array_equal(Gs, np.swapaxes(Gs, 1, 2))
    two = link_graph([[0.0, 0.0], [10.0, 0.0]], [12.0, 8.0])
    np.testing.assert_array_equal(two, [[False, True], [False, False]])


@PROPS
@given(seed=SEEDS, B=st.integers(1, 5), N=st.integers(1, 8), density=st.floats(0.0, 0.6))
def test_bridge_equals_the_literal_matrix_powers(seed, B, N, density):
    rng = np.random.default_rng(seed)
    G = rng.random((B, N, N)) < density
    for b in range(B):
        np.fill_diagonal(G[b], False)
    i = rng.integers(0, N, B)
    j = rng.integers(0, N, B)
    res = bridge(G, i, j)
    H = hops_from(G, i)
    for b in range(B):
        A = G[b].astype(np.int64)
        powers, P = [], np.eye(N, dtype=np.int64)
        for _ in range(max(N - 1, 1)):
            P = P @ A
            powers.append(P.copy())
        C = np.sum(powers, axis=0)  # C = G + G^2 + ... + G^(N-1)
        first = [next((k + 1 for k, Pk in enumerate(powers) if Pk[i[b], t] > 0), -1)
                 for t in range(N)]
        first[i[b]] = 0
        np.testing.assert_array_equal(H[b], first)
        if i[b] != j[b]:
            assert bool(res.connected[b]) == (C[i[b], j[b]] * C[j[b], i[b]] != 0)  # (5.14)
            assert res.hops_ij[b] == first[j[b]]
        else:
            assert res.connected[b] and res.hops_ij[b] == 0
        single = bridge(G[b], int(i[b]), int(j[b]))
        assert single.connected == res.connected[b] and single.hops_ji == res.hops_ji[b]


def test_thesis_sum_to_g_n_misses_the_longest_path():
    # erratum of (5.13): base - 1 antenna - agent, three nodes in a line, n = 1 antenna
    nodes = np.array([[0.0, 0.0], [20.0, 0.0], [40.0, 0.0]])
    G = link_graph(nodes, 24.0)
    assert (G.astype(int))[0, 2] == 0  # C = G^1 (n = 1): "no bridge" by the printed formula
    res = bridge(G, 0, 2)
    assert res.connected and res.hops_ij == 2 and res.hops_ji == 2


# ------------------------------------------------------------------------------------------------
# 5. virtual chain (5.2.4) and dynamic priorities (5.2.3)
# ------------------------------------------------------------------------------------------------
def test_virtual_chain_forms_from_the_base_greedily():
    ant = np.array([[40.0, 0.0], [10.0, 0.0], [25.0, 0.0], [10.0, 15.0]])
    vc = virtual_chain((0.0, 0.0), ant, agent=(42.0, 5.0), r_max=18.0)
    # base -> 1 (10 m; 3 is 18.03 m away); from 1: 2 and 3 tie at 15 m -> the lower index 2;
    # from 2: 0 (15 m; 3 is 21.2 m); from 0: 3 is 33.5 m away, out of range -> incomplete
    assert not vc.reformed
    np.testing.assert_array_equal(vc.chain, [1, 2, 0, NONE])
    assert vc.agent_antenna == 0
    vc = virtual_chain((0.0, 0.0), ant, agent=(12.0, 14.0), r_max=24.0)
    # 24 m: the same greedy order, 3 still out of range of 0; the agent is next to 3
    assert not vc.reformed and vc.agent_antenna == 3
    ant[3] = [50.0, 0.0]
    vc = virtual_chain((0.0, 0.0), ant, agent=(52.0, 0.0), r_max=18.0)
    assert vc.reformed
    np.testing.assert_array_equal(vc.chain, [1, 2, 0, 3])
    assert vc.agent_antenna == 3


def test_virtual_chain_reforms_and_keeps_the_previous_chain_when_broken():
    prev = np.array([0, 1, 2])
    # antennas swapped places: the chain re-forms in the new order
    ant = np.array([[30.0, 0.0], [15.0, 0.0], [5.0, 0.0]])
    vc = virtual_chain((0.0, 0.0), ant, agent=(31.0, 0.0), r_max=20.0, previous=prev)
    assert vc.reformed
    np.testing.assert_array_equal(vc.chain, [2, 1, 0])
    assert vc.agent_antenna == 0
    # antenna 0 wandered off: no complete chain, the previous one stays
    ant[0] = [80.0, 0.0]
    vc = virtual_chain((0.0, 0.0), ant, agent=(31.0, 0.0), r_max=20.0, previous=prev)
    assert not vc.reformed
    np.testing.assert_array_equal(vc.chain, prev)
    assert vc.agent_antenna == 1  # the agent's closest antenna, not necessarily k_n
    # per-node ranges (base first): a base of short range cannot reach the first antenna
    ant = np.array([[30.0, 0.0], [15.0, 0.0], [8.0, 0.0]])
    vc = virtual_chain((0.0, 0.0), ant, (0.0, 1.0), r_max=[5.0, 20.0, 20.0, 20.0], previous=prev)
    assert not vc.reformed and vc.chain.tolist() == prev.tolist()
    assert vc.agent_antenna == 2


@FEW
@given(seed=SEEDS, B=st.integers(1, 6), n=st.integers(1, 7))
def test_virtual_chain_batch_matches_single(seed, B, n):
    rng = np.random.default_rng(seed)
    ant = rng.uniform(-30, 30, (B, n, 2))
    base = rng.uniform(-5, 5, (B, 2))
    agent = rng.uniform(-40, 40, (B, 2))
    r = rng.uniform(10, 40, (B, n + 1))
    prev = np.stack([rng.permutation(n) for _ in range(B)])
    vc = virtual_chain(base, ant, agent, r, previous=prev)
    for b in range(B):
        one = virtual_chain(base[b], ant[b], agent[b], r[b], previous=prev[b])
        np.testing.assert_array_equal(vc.chain[b], one.chain)
        assert vc.reformed[b] == one.reformed and vc.agent_antenna[b] == one.agent_antenna
        if one.reformed:  # every link of the chain is inside the range of its previous node
            k = one.chain
            nodes = np.vstack([base[b], ant[b]])
            rr = r[b]
            for j in range(n):
                prv = 0 if j == 0 else 1 + k[j - 1]
                assert np.linalg.norm(ant[b, k[j]] - nodes[prv]) <= rr[prv]
            assert sorted(k.tolist()) == list(range(n))
    # lost antennas are left out of the chain; the agent links to an alive antenna
    alive = rng.random((B, n)) < 0.6
    vc = virtual_chain(base, ant, agent, 1e3, alive=alive)
    for b in range(B):
        k = vc.chain[b]
        assert vc.reformed[b]
        assert sorted(k[k >= 0].tolist()) == np.flatnonzero(alive[b]).tolist()
        assert (vc.agent_antenna[b] == NONE) == (not alive[b].any())
        if alive[b].any():
            assert alive[b, vc.agent_antenna[b]]


def test_dynamic_priorities_follow_5_2_3():
    pr = dynamic_priorities([2, 0, 1], agent_antenna=0, agent=3)
    assert list(pr) == [2, 0, 1, 3]
    assert pr[2] == [(OBSTACLES, None), (NEXT, 0), (PREVIOUS, BASE)]
    assert pr[0] == [(OBSTACLES, None), (KEEP_AGENT, 3), (NEXT, 1), (PREVIOUS, 2)]
    assert pr[1] == [(OBSTACLES, None), (PREVIOUS, 0)]  # the last antenna
    assert pr[3] == [(OBSTACLES, None), (COMFORT, 0), (GOAL, None)]  # the agent robot
    an = dynamic_priorities([2, 0, 1], agent_antenna=0, agent=3, order="anchored")
    assert an[0] == [(OBSTACLES, None), (PREVIOUS, 2), (KEEP_AGENT, 3), (NEXT, 1)]
    assert an[2] == [(OBSTACLES, None), (PREVIOUS, BASE), (NEXT, 0)] and an[3] == pr[3]
    tables, kinds = priority_links(an, 4, kinds=True)
    assert kinds[0].tolist() == [PREVIOUS, PREVIOUS, PREVIOUS, COMFORT]
    assert kinds[1].tolist() == [KEEP_AGENT, "", NEXT, ""]
    np.testing.assert_array_equal(tables[2][0], [0, 1])
    pr = dynamic_priorities([2, 0, 1], agent_antenna=1)
    assert pr[1] == [(OBSTACLES, None), (KEEP_AGENT, None), (PREVIOUS, 0)] and 3 not in pr
    # per env, padded chains
    both = dynamic_priorities([[1, 0, NONE], [0, 1, 2]], agent_antenna=[1, 2], agent=3)
    assert both[0][0] == [(OBSTACLES, None), (PREVIOUS, 1)] and 2 not in both[0]
    assert both[1][2] == [(OBSTACLES, None), (KEEP_AGENT, 3), (PREVIOUS, 1)]
    L = priority_links(both, 4)
    assert len(L) == 3 and L[0].shape == (2, 4, 2)
    np.testing.assert_array_equal(L[0][0], [[0, 1], [1, 3], [NONE, NONE], [3, 1]])
    np.testing.assert_array_equal(L[1][0], [[NONE, NONE], [1, 0], [NONE, NONE], [NONE, NONE]])
    np.testing.assert_array_equal(L[2][0], [[NONE, NONE], [1, BASE], [NONE, NONE], [NONE, NONE]])
    np.testing.assert_array_equal(L[0][1], [[0, 1], [1, 2], [2, 3], [3, 2]])
    np.testing.assert_array_equal(L[1][1], [[0, BASE], [1, 0], [2, 1], [NONE, NONE]])
    np.testing.assert_array_equal(L[2][1], NONE)
    with pytest.raises(InvalidInput, match="agent"):
        priority_links(dynamic_priorities([0, 1], agent_antenna=1), 2)


def test_chain_links_and_limits():
    np.testing.assert_array_equal(chain_links([3, 1, 2]), [[3, BASE], [1, 3], [2, 1]])
    np.testing.assert_array_equal(chain_links([3, 1, 2], NEXT), [[3, 1], [1, 2], [NONE, NONE]])
    np.testing.assert_array_equal(chain_links([3, 1, NONE], PREVIOUS, antenna=1), [[1, 3]])
    np.testing.assert_array_equal(chain_links([3, 1, NONE], NEXT, antenna=1), [[NONE, NONE]])
    np.testing.assert_array_equal(chain_links([[3, 1], [1, NONE]], antenna=1),
                                  [[[1, 3]], [[1, BASE]]])
    np.testing.assert_array_equal(agent_link([2, NONE], 4), [[[2, 4]], [[NONE, NONE]]])
    lo, hi = link_limits([[0, BASE], [1, 0], [NONE, NONE]], [6.0, 5.0], [16.0, 10.0],
                         base_d_max=12.0)
    np.testing.assert_allclose(lo[:2], [6.0, 6.0])
    np.testing.assert_allclose(hi[:2], [12.0, 10.0])
    task = ChainConnection(links=[[0, BASE], [1, 0], [NONE, NONE]], d_min=lo, d_max=hi)
    np.testing.assert_allclose(task.value([[13.0, 0.0], [24.0, 0.0]]), [13.0, 11.0, 0.0])
    # re-setting the chain (the chain re-formed): same slots, new links
    task = ChainConnection([0, 1], d_min=6.0, d_max=16.0)
    task.chain = [1, 0]
    np.testing.assert_array_equal(task.links, [[1, BASE], [0, 1]])
    assert task.chain.tolist() == [1, 0]


# ------------------------------------------------------------------------------------------------
# 6. bad input
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, exc, match", [
    (dict(chain=[0, 0]), InvalidInput, "chain:"),
    (dict(chain=[0, NONE, 1]), InvalidInput, "chain:"),
    (dict(chain=[0, -3]), InvalidInput, "chain:"),
    (dict(chain=[0.5, 1]), InvalidInput, "chain:"),
    (dict(chain=[[[0]]]), InvalidInput, "chain:"),
    (dict(chain=[True, False]), InvalidInput, "chain:"),
    (dict(links=[[0, 0]]), InvalidInput, "links:"),
    (dict(links=[[0, NONE]]), InvalidInput, "links:"),
    (dict(links=[0, 1]), InvalidInput, "links:"),
    (dict(chain=[0], base=(np.nan, 0.0)), InvalidInput, "base:"),
    (dict(chain=[0], base=(0.0, 0.0, 1.0)), InvalidInput, "base:"),
    (dict(chain=[0], d_min=np.nan), InvalidInput, "d_min:"),
    (dict(chain=[0], d_min=10.0, d_max=5.0), TaskDefinitionError, "d_min, d_max:"),
    (dict(chain=[0, 1], d_max=[16.0, 16.0, 16.0]), InvalidInput, "d_max:"),
    (dict(chain=[0], side="sideways"), InvalidInput, "side:"),
    (dict(chain=[0], antenna=-1), InvalidInput, "antenna:"),
    (dict(), TaskDefinitionError, "chain, links:"),
])
def test_chain_connection_rejects_bad_arguments(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        ChainConnection(**kwargs)


def test_chain_connection_rejects_bad_positions_and_batches():
    task = ChainConnection([0, 1])
    for bad in (np.zeros((2, 3)), np.array([[0.0, np.nan], [1.0, 1.0]]), np.zeros(2)):
        with pytest.raises(InvalidInput, match="p:"):
            task.value(bad)
    with pytest.raises(InvalidInput, match="links:"):
        task.value(np.zeros((1, 2)))  # robot 1 does not exist
    with pytest.raises(InvalidInput, match="sigma_d:"):
        task.error(np.zeros((2, 2)), [1.0, 2.0, 3.0])
    per_env = ChainConnection([[0, 1], [1, 0]])
    with pytest.raises(InvalidInput, match="links:"):
        per_env.value(np.zeros((2, 2)))  # per-env chains need a batch
    with pytest.raises(InvalidInput, match="links:"):
        per_env.value(np.zeros((3, 2, 2)))  # of that many envs
    with pytest.raises(InvalidInput, match="base:"):
        ChainConnection([0], base=np.zeros((2, 2))).value(np.ones((1, 2)))
    with pytest.raises(InvalidInput, match="alive:"):
        task.value(np.zeros((1, 2, 2)), alive=np.ones((1, 3), bool))
    assert issubclass(InvalidInput, NSBError)


@pytest.mark.parametrize("call, match", [
    (lambda: link_graph(np.zeros((3, 3)), 1.0), "p:"),
    (lambda: link_graph([[0.0, np.nan]], 1.0), "p:"),
    (lambda: link_graph(np.zeros((3, 2)), [1.0, 2.0]), "r_max:"),
    (lambda: link_graph(np.zeros((3, 2)), -1.0), "r_max:"),
    (lambda: link_graph(np.zeros((3, 2)), np.nan), "r_max:"),
    (lambda: bridge(np.zeros((2, 3), bool), 0, 1), "G:"),
    (lambda: bridge(np.full((2, 2), 0.5), 0, 1), "G:"),
    (lambda: bridge(np.zeros((2, 2), bool), 0, 2), "j:"),
    (lambda: bridge(np.zeros((2, 2), bool), 0.5, 1), "i:"),
    (lambda: hops_from(np.zeros((3, 2, 2), bool), [0, 1]), "source:"),
    (lambda: virtual_chain((0, 0), np.zeros((3, 3)), (0, 0), 10.0), "antennas:"),
    (lambda: virtual_chain((0, np.nan), np.zeros((3, 2)), (0, 0), 10.0), "base:"),
    (lambda: virtual_chain((0, 0), np.zeros((3, 2)), (0, 0, 0), 10.0), "agent:"),
    (lambda: virtual_chain((0, 0), np.zeros((3, 2)), (0, 0), [1.0, 2.0]), "r_max:"),
    (lambda: virtual_chain((0, 0), np.zeros((3, 2)), (0, 0), 10.0, previous=[0, 1]),
     "previous:"),
    (lambda: virtual_chain((0, 0), np.zeros((3, 2)), (0, 0), 10.0, previous=[0, 1, 1]),
     "previous:"),
    (lambda: virtual_chain((0, 0), np.zeros((2, 3, 2)), (0, 0), 10.0,
                           alive=np.ones((2, 2), bool)), "alive:"),
    (lambda: dynamic_priorities([0, 1], agent_antenna=5), "agent_antenna:"),
    (lambda: dynamic_priorities([0, 1], agent_antenna=1, agent=0), "agent:"),
    (lambda: dynamic_priorities([0, 1], agent_antenna=1, order="random"), "order:"),
    (lambda: chain_links([0, 1], side="up"), "side:"),
    (lambda: agent_link(2, 2), "agent_antenna:"),
    (lambda: link_limits([[0, 5]], [1.0], [2.0]), "links:"),
])
def test_graph_and_chain_helpers_reject_bad_input(call, match):
    with pytest.raises(InvalidInput, match=match):
        call()
