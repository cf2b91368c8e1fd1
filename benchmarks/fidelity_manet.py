"""MANET fidelity: the NSB expert against the thesis' outcome (5.2.5), over seeds.

    python benchmarks/fidelity_manet.py [--seeds 16] [--variant obstacles building hard] [KEY=VALUE ...]

Runs ``--seeds`` episodes per variant in one native batched env (env b seeded b) with the NSB
expert and prints, per variant, the thesis' criteria:

* steps without the bridge (5.15) (thesis: never; with the lossy radio, the links that are up);
* steps without the bridge of the range graph alone (the geometry the controller keeps);
* the smallest distance between two robots (antennas and the robot), m (safe distance 4 m), and
  from the robot and from an antenna to a wall, m (safe distance 10 m);
* the robot reaches its last goal: the success rate and the median time (thesis, scenario A:
  about 120 s);
* the share of steps whose greedy chain (5.2.4) spans every antenna (else the previous chain is
  kept).

Extra ``KEY=VALUE`` arguments are config overrides (``priority_order='thesis'``,
``pull_distance=None``).
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.controllers.obstacle import segment_closest_points  # noqa: E402
from nsb_gym.envs import manet_v0 as mv  # noqa: E402


def run(variant, seeds, overrides):
    """One batched run of ``seeds`` envs; returns a dict of per-env criteria."""
    env = mv.VectorEnv(num_envs=seeds, variant=variant, **overrides)
    env.reset(seed=0)
    sc, sim = env.scenario, env.sim
    T = env.config.max_steps
    broken = np.zeros(seeds, int)
    broken_range = np.zeros(seeds, int)
    complete = np.zeros(seeds)
    robot_gap = np.full(seeds, np.inf)
    wall_gap = np.full(seeds, np.inf)
    robot_wall = np.full(seeds, np.inf)
    t_success = np.full(seeds, np.nan)
    walls = sc._walls
    for k in range(T):
        obs, r, term, trunc, info = env.step(env.expert_action())
        if k == T - 1:
            break  # the last step's info is the reset's (next-step autoreset)
        broken += ~info["connected"]
        broken_range += ~info["connected_range"]
        complete += info["chain_complete"]
        p, al = sim.true_positions, sim.alive
        d = np.hypot(*(p[:, :, None] - p[:, None]).transpose(3, 0, 1, 2))
        d[:, np.arange(p.shape[1]), np.arange(p.shape[1])] = np.inf
        d[~(al[:, :, None] & al[:, None, :])] = np.inf
        robot_gap = np.minimum(robot_gap, d.min(axis=(1, 2)))
        w = segment_closest_points(p.reshape(-1, 2), walls).reshape(seeds, p.shape[1], -1, 2)
        dw = np.hypot(*(w - p[:, :, None]).transpose(3, 0, 1, 2))
        dw[~al] = np.inf
        dw = dw.min(axis=2)
        robot_wall = np.minimum(robot_wall, dw[:, -1])
        wall_gap = np.minimum(wall_gap, dw[:, :-1].min(axis=1))
        new = info["success"] & np.isnan(t_success)
        t_success[new] = info["sim_time"][new]
    return dict(broken=broken, broken_range=broken_range, robot_gap=robot_gap,
                wall_gap=wall_gap, robot_wall=robot_wall, success=~np.isnan(t_success), t_success=t_success,
                complete=complete / (T - 1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--variant", nargs="+", default=["obstacles", "building", "hard"])
    ap.add_argument("overrides", nargs="*", help="config KEY=VALUE")
    args = ap.parse_args()
    over = {}
    variants = [v for v in args.variant if "=" not in v]  # --variant a b KEY=VALUE
    for kv in args.overrides + [v for v in args.variant if "=" in v]:
        k, v = kv.split("=", 1)
        try:
            over[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            over[k] = v
    print(f"seeds 0..{args.seeds - 1}, overrides {over or 'none'}")
    print("| variant | envs with a lost bridge | steps without the bridge (mean) | without the "
          "range bridge (mean) | closest robots (m) | robot to a wall (m) | antenna to a wall (m) "
          "| goal reached | median time (s) | chain spans all (share of steps) | wall time (s) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for variant in variants:
        t0 = time.perf_counter()
        res = run(variant, args.seeds, over)
        wall = time.perf_counter() - t0
        ts = res["t_success"][res["success"]]
        med = f"{np.median(ts):.0f}" if ts.size else "n/a"
        print(f"| {variant} | {(res['broken'] > 0).sum()}/{args.seeds} | {res['broken'].mean():.1f} | "
              f"{res['broken_range'].mean():.1f} | {res['robot_gap'].min():.2f} | "
              f"{res['robot_wall'].min():.2f} | {res['wall_gap'].min():.2f} | {res['success'].sum()}/{args.seeds} | {med} | "
              f"{res['complete'].mean():.2f} | {wall:.0f} |", flush=True)


if __name__ == "__main__":
    main()
