"""How much of a residual reaches the robots, per saturation mode (issue 14, item 1).

    python benchmarks/residual_authority.py [--mission rigid_formation] [--seed 7] [--scale 0.1]
        [--steps 400] [--episodes 4]

Runs :class:`~nsb_gym.wrappers.ResidualNSB` on ``nsb_gym/<Mission>-v0`` with uniform random
residuals in [-1, 1] (the same draws for every mode) and prints, per ``saturation`` mode:

* the share of steps whose command saturated;
* the share of steps whose projection broke (``J_A delta != 0`` above 1e-9; the guarantee lost);
* the largest ``null_violation``;
* the authority: the mean over steps of ``|u - u_nsb| / |scale * residual|``, and its mean over
  the saturated steps alone.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402

import nsb_gym  # noqa: E402, F401
from nsb_gym.envs.registry import MISSIONS  # noqa: E402
from nsb_gym.wrappers import ResidualNSB  # noqa: E402
from nsb_gym.wrappers.residual import SATURATIONS  # noqa: E402


def run(mission, saturation, seed, scale, steps, episodes):
    env = ResidualNSB(gym.make(MISSIONS[mission]), scale=scale, saturation=saturation)
    rng = np.random.default_rng(seed)
    sat, broken, viol, auth, auth_sat = [], [], [], [], []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        for _ in range(steps):
            a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            _, _, term, trunc, info = env.step(a)
            sat.append(info["saturated"])
            broken.append(info["projection_broken"])
            viol.append(info["null_violation"])
            auth.append(info["authority"])
            if info["saturated"]:
                auth_sat.append(info["authority"])
            if term or trunc:
                break
    return (np.mean(sat), np.mean(broken), np.max(viol), np.mean(auth),
            np.mean(auth_sat) if auth_sat else float("nan"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="rigid_formation", choices=sorted(MISSIONS))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--scale", type=float, default=0.1)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--episodes", type=int, default=4)
    args = ap.parse_args()
    print(f"{args.mission}, seeds {args.seed}..{args.seed + args.episodes - 1}, scale {args.scale}, "
          f"{args.steps} steps per episode, uniform random residuals")
    print("| saturation | saturated steps | projection broken | max null_violation | authority "
          "(mean) | authority on saturated steps |")
    print("|---|---:|---:|---:|---:|---:|")
    for mode in SATURATIONS:
        s, b, v, a, a_s = run(args.mission, mode, args.seed, args.scale, args.steps, args.episodes)
        print(f"| {mode} | {s:.0%} | {b:.0%} | {v:.1e} | {a:.2f} | {a_s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
