"""Is there room for a residual on the drift variant? An oracle that knows the current.

    python benchmarks/oracle_residual.py [--mission rigid_formation] [--ideal open] [--seeds 8]
        [--scale 0.3]

Runs, over ``--seeds`` seeds (one batched env, env b seeded b): the NSB expert on the ideal
variant and on ``"drift"``; then :class:`~nsb_gym.wrappers.ResidualNSBVector` on ``"drift"``
with an oracle residual, ``-current / (max_speed * scale)`` for every robot (clipped to [-1, 1]),
under three projections: the default (every active task but the lowest protected),
``levels=1`` (only the obstacle level protected) and ``project="none"``. It prints the return,
the success at the end and the share of the NSB gap (drift against ideal) each one recovers.

A uniform current is a team translation, and a translation changes the barycenter. So the
default projection, which protects the barycenter task, removes all of it. What a learned residual
could gain on this variant is bounded by these rows.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.core import model_errors  # noqa: E402
from nsb_gym.envs.registry import load  # noqa: E402
from nsb_gym.wrappers import ResidualNSBVector  # noqa: E402


def run(mission, variant, seeds, scale, wrapper=None):
    venv = load(mission).VectorEnv(num_envs=seeds, variant=variant)
    env = venv if wrapper is None else ResidualNSBVector(venv, scale=scale, **wrapper)
    env.reset(seed=0)
    sim, cfg, n = venv.sim, venv.config, venv.n_robots
    ret = np.zeros(seeds)
    ok = np.zeros(seeds, dtype=bool)
    for _ in range(cfg.max_steps - 1):
        if wrapper is None:
            a = venv.expert_action()
        else:
            cur = model_errors.drift_velocity(cfg, sim.drift_angle, sim.time)  # (B, 2) m/s
            a = np.broadcast_to(np.clip(-cur[:, None, :] / (cfg.max_speed * scale), -1, 1),
                                (seeds, n, 2)).reshape(seeds, -1)
        _, r, _, _, info = env.step(a)
        ret += r
        ok = info["success"]
    return ret, ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="rigid_formation")
    ap.add_argument("--ideal", default="open")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--scale", type=float, default=0.3)
    args = ap.parse_args()
    m, s = args.mission, args.seeds
    base, ok0 = run(m, args.ideal, s, args.scale)
    drift, ok1 = run(m, "drift", s, args.scale)
    gap = base.mean() - drift.mean()
    print(f"{m}, seeds 0..{s - 1}, residual scale {args.scale}")
    print("| run | return (mean) | success at the end | share of the NSB gap recovered |")
    print("|---|---:|---:|---:|")
    print(f"| NSB, {args.ideal} | {base.mean():.1f} | {ok0.mean():.0%} | |")
    print(f"| NSB, drift | {drift.mean():.1f} | {ok1.mean():.0%} | 0 % |")
    for name, w in (("oracle, default projection", {}), ("oracle, levels=1", {"levels": 1}),
                    ("oracle, project='none'", {"project": "none"})):
        r, ok = run(m, "drift", s, args.scale, w)
        print(f"| {name} | {r.mean():.1f} | {ok.mean():.0%} | {(r.mean() - drift.mean()) / gap:.0%} |",
              flush=True)


if __name__ == "__main__":
    main()
