"""Mission 3 (switching circle) outcome over many seeds: contacts, swaps, success.

Compares the mission's default obstacle supervisor (three closest-first levels, braking rows, the
ball fed forward, lambda_o = 2) with the literal thesis rule (one closest obstacle per robot,
active only inside d, lambda_o = 1), with the NSB expert on seeds 0..N-1.

    python benchmarks/fidelity_mission3.py --seeds 48 [--variant hard]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs import circular_formation_v0  # noqa: E402

LITERAL = dict(obstacle_levels=1, braking=False, activation_range=0.16, ball_activation_range=0.30,
               ball_feedforward=False, gain_obstacle=1.0)


def run(seed, **kwargs):
    """One NSB episode; returns (contacts by kind, swaps done, success, max barycenter error)."""
    env = circular_formation_v0.parallel_env(**kwargs)
    env.reset(seed=seed)
    eb = 0.0
    while env.agents:
        _, _, _, _, infos = env.step(env.expert_actions())
        info = next(iter(infos.values()))
        if info["sim_time"] > 10.0:
            eb = max(eb, info["task_errors"]["barycenter"])
    return dict(env.sim.world.contacts), env.scenario.swaps, bool(info["success"]), eb


def main(argv=None):
    """Print one table row per supervisor."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=48)
    ap.add_argument("--variant", default="switching")
    args = ap.parse_args(argv)
    print(f"mission 3 ({args.variant}), NSB expert, seeds 0..{args.seeds - 1}\n")
    print("| supervisor | seeds with a contact | contacts robot-robot / ball / wall | "
          "three swaps | success | max barycenter error after 10 s (m) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, kw in (("default", {}), ("literal thesis rule", LITERAL)):
        rows = [run(s, variant=args.variant, **kw) for s in range(args.seeds)]
        tot = {k: sum(r[0][k] for r in rows) for k in ("robot_robot", "robot_ball", "robot_wall")}
        hit = sum(sum(r[0].values()) > 0 for r in rows)
        print(f"| {name} | {hit} | {tot['robot_robot']} / {tot['robot_ball']} / {tot['robot_wall']} | "
              f"{sum(r[1] == 3 for r in rows)} | {sum(r[2] for r in rows)} | "
              f"{np.max([r[3] for r in rows]):.2f} |", flush=True)


if __name__ == "__main__":
    main()
