"""Thesis outcomes of the NSB expert over many seeds (not only the tested ones).

For each mission variant: seeds with any contact (robot-robot, robot-obstacle, robot-ball,
robot-wall), the mission's success flag at the end, and mission-specific checks:

* rigid_formation: formation held at t = 30 s (thesis: reached in about 20 s);
* circular_formation: the three swaps done.

Each mission's default obstacle supervisor is printed beside the thesis' literal rule (one closest
obstacle per robot, active only inside d; the mission's ``LITERAL_OBSTACLE_RULE`` kwargs).

    python benchmarks/fidelity.py --mission circular_formation --seeds 48 [--variant hard]
    python benchmarks/fidelity.py --mission rigid_formation --variant static_obstacles --seeds 48
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.missions import circular_formation, rigid_formation  # noqa: E402
from nsb_gym.envs.registry import load  # noqa: E402


def run(mission, seed, **kwargs):
    """One NSB episode: (contacts by kind, success at the end, mission check, max barycenter error
    after 10 s)."""
    env = load(mission).parallel_env(**kwargs)
    env.reset(seed=seed)
    eb, check = 0.0, None
    while env.agents:
        _, _, _, _, infos = env.step(env.expert_actions())
        info = next(iter(infos.values()))
        if info["sim_time"] > 10.0:
            eb = max(eb, info["task_errors"]["barycenter"])
        if mission == "rigid_formation" and abs(info["sim_time"] - 30.0) < 1e-6:
            check = bool(info["success"])
    if mission == "circular_formation":
        check = env.scenario.swaps == env.config.n_swaps
    return dict(env.sim.world.contacts), bool(info["success"]), check, eb


def main(argv=None):
    """Print one table row per supervisor."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="circular_formation",
                    choices=["rigid_formation", "circular_formation"])
    ap.add_argument("--variant", default=None)
    ap.add_argument("--seeds", type=int, default=48)
    args = ap.parse_args(argv)
    kw = {} if args.variant is None else {"variant": args.variant}
    checks = {"rigid_formation": "formation at 30 s", "circular_formation": "three swaps"}
    check = checks[args.mission]
    variant = args.variant or "default variant"
    print(f"{args.mission} ({variant}), NSB expert, seeds 0..{args.seeds - 1}\n")
    print("| supervisor | seeds with a contact | contacts robot-robot / obstacle / ball / wall | "
          f"{check} | success at the end | max barycenter error after 10 s (m) |")
    print("|---|---:|---:|---:|---:|---:|")
    literal = {"rigid_formation": rigid_formation.LITERAL_OBSTACLE_RULE,
               "circular_formation": circular_formation.LITERAL_OBSTACLE_RULE}[args.mission]
    sups = [("default", {}), ("literal thesis rule", literal)]
    keys = ("robot_robot", "robot_obstacle", "robot_ball", "robot_wall")
    for name, extra in sups:
        rows = [run(args.mission, s, **kw, **extra) for s in range(args.seeds)]
        tot = " / ".join(str(sum(r[0][k] for r in rows)) for k in keys)
        hit = sum(sum(r[0].values()) > 0 for r in rows)
        print(f"| {name} | {hit} | {tot} | {sum(bool(r[2]) for r in rows)} | "
              f"{sum(r[1] for r in rows)} | {np.max([r[3] for r in rows]):.2f} |", flush=True)


if __name__ == "__main__":
    main()
