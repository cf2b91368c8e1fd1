"""Vessel fleet fidelity: the NSB expert against the thesis' outcome (5.1.5), over seeds.

    python benchmarks/fidelity_vessel.py [--seeds 8] [--variant fjord] [--duration 1200] [KEY=VALUE ...]

Runs ``--seeds`` episodes in one native batched env (env b seeded b) with the NSB expert and
prints, per variant, the thesis' criteria:

* the closest approach of a vessel to an obstacle or another vessel, m (thesis: > 30 m); it is
  ``60 - max obstacle violation``, centre to centre (point obstacles and coasts: their centres
  and axes);
* the final barycenter and formation errors, m (the barycenter reaches [800, 0] m, the formation
  re-forms after the bottleneck);
* the current estimate's final error relative to |w| (thesis: converges to w);
* the final angle between each vessel's heading and the direction against the estimated
  current, deg (thesis: the ships face the current).

Extra ``KEY=VALUE`` arguments are config overrides (``start_noise=1.0``, ``gain_formation=0.03``).
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs import vessel_fleet_v0 as vf  # noqa: E402


def run(variant, seeds, duration, overrides):
    """One batched run; returns the per-env criteria."""
    env = vf.VectorEnv(num_envs=seeds, variant=variant, duration=duration, **overrides)
    env.reset(seed=0)
    worst = np.zeros(seeds)
    steps = env.config.max_steps
    for _ in range(steps):
        _, _, _, trunc, info = env.step(env.expert_action())
        if trunc.any():
            break
        worst = np.maximum(worst, info["task_errors"]["obstacle"])
    w = np.asarray(env.config.current, float)
    est = info["current_estimate"]
    cur_err = np.linalg.norm(est - w, axis=1) / np.linalg.norm(w)
    against = np.arctan2(-est[:, 1], -est[:, 0])
    head = info["headings"]
    dpsi = np.degrees(np.abs((head - against[:, None] + np.pi) % (2 * np.pi) - np.pi)).max(axis=1)
    return dict(closest=60.0 - worst, bary=info["task_errors"]["barycenter"],
                form=info["task_errors"]["formation"], current=cur_err, heading=dpsi,
                holding=info["holding"], success=info["success"])


def main(argv=None):
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--variant", action="append")
    ap.add_argument("--duration", type=float, default=1200.0)
    ap.add_argument("overrides", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)
    overrides = {}
    for kv in args.overrides:
        k, v = kv.split("=", 1)
        try:
            overrides[k] = ast.literal_eval(v)
        except (ValueError, SyntaxError):
            overrides[k] = v
    variants = args.variant or ["fjord", "obstacle_field", "hard"]
    print(f"vessel fleet, NSB expert, {args.seeds} seeds, {args.duration:.0f} s, overrides "
          f"{overrides or 'none'}\n")
    print("| variant | closest approach m (thesis > 30): min / median | seeds > 30 m | final "
          "|e_b| m median | final |e_f| m median | current error median | heading vs current "
          "deg median | holding | success |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for variant in variants:
        t0 = time.perf_counter()
        r = run(variant, args.seeds, args.duration, overrides)
        print(f"| {variant} | {r['closest'].min():.1f} / {np.median(r['closest']):.1f} | "
              f"{int((r['closest'] > 30).sum())}/{args.seeds} | {np.median(r['bary']):.1f} | "
              f"{np.median(r['form']):.1f} | {100 * np.median(r['current']):.1f} % | "
              f"{np.median(r['heading']):.0f} | {int(r['holding'].sum())}/{args.seeds} | "
              f"{int(r['success'].sum())}/{args.seeds} |  ({time.perf_counter() - t0:.0f} s)",
              flush=True)


if __name__ == "__main__":
    main()
