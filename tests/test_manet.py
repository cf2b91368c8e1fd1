"""The MANET environments (issue 13): the team link tables, the NSB expert against the thesis'
outcome (5.2.5) over seeds, the scripted robot and the robot agent, antenna failure (a chain that
must re-form and one that cannot), the lossy radio, the reported state and the rendering.

The API checkers (Gymnasium, PettingZoo parallel API and seed tests, SB3), copies and bad input
run on every mission, MANET included, in ``test_env_api.py``, ``test_copy.py``,
``test_api_misuse.py`` and ``test_config_fields.py``; the chain task, the communication model
and the virtual chain in ``test_manet_controllers.py``."""

from __future__ import annotations

import numpy as np
import pytest

from nsb_gym.controllers.manet import NONE, dynamic_priorities, priority_links
from nsb_gym.controllers.obstacle import segment_closest_points
from nsb_gym.envs import manet_v0 as mv
from nsb_gym.envs.missions.manet import team_links

KIND = {"next": 1, "previous": 2, "agent": 3, "comfort": 4, "": 0}


@pytest.mark.parametrize("order", ["anchored", "thesis"])
def test_team_links_equal_the_per_robot_stacks_of_5_2_3(order):
    rng = np.random.default_rng(0)
    B, m = 40, 6
    chains = np.full((B, m), NONE)
    closest = np.zeros(B, dtype=np.int64)
    for b in range(B):
        L = rng.integers(1, m + 1)
        chains[b, :L] = rng.permutation(m)[:L]
        closest[b] = chains[b, rng.integers(0, L)] if rng.random() < 0.9 else NONE
    links, kinds = team_links(chains, closest, m, order)
    for b in range(B):
        pr = dynamic_priorities(chains[b], closest[b], agent=m, order=order)
        ref, ref_k = priority_links(pr, m + 1, kinds=True)
        for lv in range(3):
            np.testing.assert_array_equal(links[lv, b], ref[lv], err_msg=f"env {b} level {lv}")
            np.testing.assert_array_equal(kinds[lv, b], [KIND[k] for k in ref_k[lv]])


def _run(variant, seeds, **kw):
    env = mv.VectorEnv(num_envs=seeds, variant=variant, **kw)
    env.reset(seed=0)
    sim, sc = env.sim, env.scenario
    T = env.config.max_steps
    out = dict(broken=np.zeros(seeds, int), robot_gap=np.full(seeds, np.inf),
               wall_robot=np.full(seeds, np.inf), wall_antenna=np.full(seeds, np.inf),
               t_success=np.full(seeds, np.nan))
    m = sc.m
    for k in range(T - 1):
        _, _, _, _, info = env.step(env.expert_action())
        out["broken"] += ~info["connected"]
        p = sim.true_positions
        d = np.hypot(*(p[:, :, None] - p[:, None]).transpose(3, 0, 1, 2))
        d[:, np.arange(m + 1), np.arange(m + 1)] = np.inf
        out["robot_gap"] = np.minimum(out["robot_gap"], d.min(axis=(1, 2)))
        w = segment_closest_points(p.reshape(-1, 2), sc._walls).reshape(seeds, m + 1, -1, 2)
        dw = np.hypot(*(w - p[:, :, None]).transpose(3, 0, 1, 2)).min(axis=2)
        out["wall_robot"] = np.minimum(out["wall_robot"], dw[:, m])
        out["wall_antenna"] = np.minimum(out["wall_antenna"], dw[:, :m].min(axis=1))
        new = info["success"] & np.isnan(out["t_success"])
        out["t_success"][new] = info["sim_time"][new]
    return out


def test_expert_scenario_a_keeps_the_bridge_and_reaches_the_goal_in_about_120_s():
    """Scenario A over 8 seeds (``benchmarks/fidelity_manet.py`` runs 16): the bridge (5.15)
    holds at every step in every seed; the robots keep their distances (4 m between robots and
    10 m from walls for the robot, the thesis' margin, less one step of travel; the antennas,
    pulled by their links, stay more than 5 m from walls); the robot reaches the goal in most
    seeds, in about 120 s."""
    r = _run("obstacles", 8)
    assert (r["broken"] == 0).all()
    assert r["robot_gap"].min() > 3.0
    assert r["wall_robot"].min() > 9.0 and r["wall_antenna"].min() > 5.0
    ok = ~np.isnan(r["t_success"])
    assert ok.sum() >= 5
    assert 100.0 < np.median(r["t_success"][ok]) < 150.0


def test_expert_scenario_b_keeps_the_bridge_and_reaches_the_goals():
    """Scenario B (the building, 10 antennas, 5 goals through via-points) over 4 seeds."""
    r = _run("building", 4)
    assert (r["broken"] == 0).all()
    assert r["robot_gap"].min() > 3.0
    assert r["wall_robot"].min() > 9.0 and r["wall_antenna"].min() > 5.0
    assert (~np.isnan(r["t_success"])).sum() >= 3


def test_the_scripted_robot_runs_its_own_stack_and_as_an_agent_the_expert_is_the_same():
    """The robot is a scripted slot by default (7 agents, the antennas); with ``robot_agent`` it
    is an agent too, and the expert for it reproduces the scripted run (to the float32 rounding
    of an agent's action: the scripted slot takes the float64 expert action)."""
    a = mv.parallel_env()
    b = mv.parallel_env(robot_agent=True)
    assert a.possible_agents == [f"antenna_{i}" for i in range(7)]
    assert b.possible_agents == a.possible_agents + ["robot"]
    a.reset(seed=3)
    b.reset(seed=3)
    for _ in range(60):
        a.step(a.expert_actions())
        b.step(b.expert_actions())
    np.testing.assert_allclose(a.robot_position, b.robot_position, atol=1e-6)
    np.testing.assert_allclose(a.positions, b.positions[:7], atol=1e-6)
    assert np.linalg.norm(a.robot_position - np.array([10.0, 10.0])) > 5.0  # it moved
    # a robot agent that stands still stays (nothing scripts it any more)
    b.reset(seed=3)
    p0 = b.robot_position.copy()
    for _ in range(20):
        acts = b.expert_actions()
        acts["robot"] = np.zeros(2, np.float32)
        b.step(acts)
    np.testing.assert_allclose(b.robot_position, p0, atol=1e-9)


def test_info_and_the_typed_state():
    env = mv.parallel_env()
    _, infos = env.reset(seed=0)
    info = infos["antenna_0"]
    assert info["connected"] and info["connected_range"] and info["hops"] >= 1
    assert info["chain"].shape == (7,) and sorted(info["chain"].tolist()) == list(range(7))
    assert info["chain_complete"] and 0 <= info["robot_antenna"] < 7
    assert not info["success"] and info["waypoint"] == 0
    np.testing.assert_array_equal(env.base_position, [0.0, 0.0])
    np.testing.assert_allclose(env.robot_position, [10.0, 10.0])
    g = mv.GymEnv()
    g.reset(seed=0)
    np.testing.assert_allclose(g.unwrapped.robot_position, [10.0, 10.0])
    v = mv.VectorEnv(num_envs=3)
    v.reset(seed=0)
    assert v.robot_position.shape == (3, 2) and v.base_position.shape == (2,)


LINE = ((12.0, 0.0), (24.0, 0.0), (36.0, 0.0))


def _failure_run(fail_mode, antenna_start, steps=40, fail_antenna=1, robot=(46.0, 0.0),
                 hold_robot=False, **kw):
    """Antenna ``fail_antenna`` fails at 3 s; the robot at ``robot`` with that as its goal (or,
    ``hold_robot``, an agent that holds still)."""
    env = mv.VectorEnv(num_envs=1, n_robots=len(antenna_start), antenna_start=antenna_start,
                       robot_start=robot, route=(robot,), fail_antenna=fail_antenna,
                       fail_time=3.0, fail_mode=fail_mode, robot_agent=hold_robot, **kw)
    _, info = env.reset(seed=0)
    log = [info]
    for _ in range(steps):
        a = env.expert_action()
        if hold_robot:
            a[:, -2:] = 0.0
        _, _, _, _, info = env.step(a)
        log.append(info)
    return env, log


def test_a_stopped_antenna_stays_and_still_relays():
    env, log = _failure_run("stop", LINE)
    p_fail = env.positions[0, 1].copy()
    assert all(i["connected"][0] for i in log)
    for _ in range(20):
        env.step(env.expert_action())
    np.testing.assert_array_equal(env.positions[0, 1], p_fail)


def test_a_leaving_antenna_the_chain_reforms_where_it_can():
    """Four antennas with one spare near the middle: antenna 1 leaves, antenna 3 takes its place
    and the bridge holds at every step."""
    start = LINE + ((24.0, 8.0),)
    env, log = _failure_run("leave", start, steps=60)
    assert not env.alive[0, 1]
    assert all(i["connected"][0] for i in log)
    chain = log[-1]["chain"][0]
    assert 1 not in chain.tolist() and log[-1]["chain_complete"][0]
    assert sorted(chain[chain >= 0].tolist()) == [0, 2, 3]


STRETCHED = ((16.0, 0.0), (32.0, 0.0), (48.0, 0.0))  # base - 0 - 1 - 2 at d_max


def test_a_leaving_antenna_the_bridge_is_reported_lost_and_reforms_as_the_robot_gives_way():
    """The stretched line base - 0 - 1 - 2 (16 m links) and the robot 12 m beyond: antenna 1
    leaves, 0 and 2 are 32 m apart, beyond the 24 m range: the env reports the bridge lost (and
    the greedy chain incomplete). The kept chain pulls 2 back to 0, the robot follows it (its
    comfort task), and the chain and the bridge re-form."""
    env, log = _failure_run("leave", STRETCHED, steps=120, robot=(60.0, 0.0))
    t = np.array([i["sim_time"][0] for i in log])
    ok = np.array([i["connected"][0] for i in log])
    assert ok[t < 3.0].all()
    lost = np.flatnonzero(~ok)
    assert lost.size and t[lost[0]] == pytest.approx(3.0)
    assert not log[lost[0]]["chain_complete"][0]
    assert ok[-10:].all() and log[-1]["chain_complete"][0]
    assert env.robot_position[0, 0] < 60.0 - 5.0


def test_a_leaving_antenna_the_env_reports_a_bridge_it_cannot_keep():
    """The same line with the robot an agent that holds still at 66 m: antenna 0 stays within
    d_max = 16 m of the base, so antenna 2 would have to be within 24 m of both 0 and the robot
    (at most 40 m and at least 42 m out): the bridge cannot be kept, and the env reports it lost
    for the rest of the run."""
    env, log = _failure_run("leave", STRETCHED, steps=120, robot=(66.0, 0.0), hold_robot=True)
    t = np.array([i["sim_time"][0] for i in log])
    ok = np.array([i["connected"][0] for i in log])
    assert ok[t < 3.0].all() and not ok[t >= 3.0].any()


def test_the_lossy_radio_drops_links_the_range_bridge_keeps():
    env = mv.VectorEnv(num_envs=4, variant="hard", link_loss=0.3)
    env.reset(seed=0)
    lost = lost_range = 0
    for _ in range(100):
        _, _, _, _, info = env.step(env.expert_action())
        lost += (~info["connected"]).sum()
        lost_range += (~info["connected_range"]).sum()
    assert lost > 0 and lost_range == 0


def test_rendering_draws_the_chain_the_links_the_zones_and_the_walls():
    env = mv.VectorEnv(num_envs=1, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.dtype == np.uint8
    sc = env.scenario
    state = sc.draw_state(env.sim, 0)
    assert len(state["circles"]) == 7 and len(state["links"]) >= 8
    assert state["chain"].shape == (8, 2) and state["marked"].shape == (1, 2)
    # the chain and the rings change pixels
    plain = env.sim.scenario.draw_state
    env.sim.scenario.draw_state = lambda sim, b: {}
    try:
        bare = env.render()
    finally:
        env.sim.scenario.draw_state = plain
    assert (frame != bare).any(axis=2).sum() > 500


def test_bad_manet_options_are_clear_errors():
    for bad, match in ((dict(antenna_start=((0.0, 0.0),)), "antenna_start"),
                       (dict(fail_antenna=9), "fail_antenna"),
                       (dict(fail_mode="explode"), "fail_mode"),
                       (dict(priority_order="random"), "priority_order"),
                       (dict(antenna_power=(1.0, 2.0)), "antenna_power"),
                       (dict(d_min=20.0), "d_min"),
                       (dict(link_loss=1.5), "link_loss")):
        with pytest.raises(ValueError, match=match):
            mv.VectorEnv(num_envs=1, **bad)


def test_residual_projection_keeps_every_protected_chain_row():
    """The residual projector's rows of a ChainConnection (per-env link tables, batched, no loop
    over the envs): a projected residual leaves every protected link distance unchanged to first
    order (the exact Jacobian, head and tail), env by env."""
    from nsb_gym.controllers.manet import ChainConnection
    from nsb_gym.controllers.projection import batch_projector_from_parts, batch_task_parts

    rng = np.random.default_rng(5)
    B, m = 6, 5
    p = rng.uniform(-30, 30, (B, m + 1, 2))
    chains = np.array([rng.permutation(m) for _ in range(B)])
    closest = rng.integers(0, m, B)
    links, _ = team_links(chains, closest, m, "anchored")
    tasks = [ChainConnection(links=links[lv], owned=True, d_min=6.0, d_max=12.0) for lv in range(3)]
    alive = np.ones((B, m + 1), dtype=bool)
    parts = batch_task_parts(p, alive, tasks)
    proj = batch_projector_from_parts(alive, parts, np.ones((B, 3), dtype=bool))
    d = proj.project(rng.normal(size=(B, m + 1, 2)))
    assert np.abs(d).max() > 0.1  # something is left to move
    for b in range(B):
        for lv, t in enumerate(tasks):
            single = ChainConnection(links=links[lv, b], owned=True, d_min=6.0, d_max=12.0)
            J = single.full_jacobian(p[b])
            np.testing.assert_allclose(J @ d[b].reshape(-1), 0.0, atol=1e-9)


def test_the_chain_search_finds_the_order_the_greedy_chain_misses():
    """Base at 0, antennas at (10, 0), (20, 0), (0, 15), range 24 m: the greedy chain takes 0
    (10 m), then 1 (10 m from 0) and dead-ends (2 is 25 m from 1), so the thesis' rule keeps
    the previous chain; the search backtracks to base - 2 - 0 - 1, which spans every antenna."""
    from nsb_gym.controllers.manet import virtual_chain

    A = np.array([[10.0, 0.0], [20.0, 0.0], [0.0, 15.0]])
    greedy = virtual_chain((0.0, 0.0), A, (30.0, 0.0), 24.0, previous=[2, 1, 0])
    assert not greedy.reformed and greedy.chain.tolist() == [2, 1, 0]  # the previous one kept
    found = virtual_chain((0.0, 0.0), A, (30.0, 0.0), 24.0, previous=[2, 1, 0], search=100)
    assert found.reformed and found.chain.tolist() == [2, 0, 1]
    assert found.agent_antenna == 1
    with pytest.raises(ValueError, match="search"):
        virtual_chain((0.0, 0.0), A, (30.0, 0.0), 24.0, search=-1)
