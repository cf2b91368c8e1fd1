"""Escort outcomes of the NSB expert on one batch against single envs, over many seeds.

Where a robot touches the ball (or another robot) the batch and the single env may resolve the
contact in a different solver order, so their trajectories may part; their outcomes should not.
For seeds 0..S-1 this runs one batch of S envs (``reset(seed=0)``: env i seeded i) and S single
envs seeded 0..S-1 over a whole episode, and reports for both the seeds with a contact and the
seeds with success at the end.

    python benchmarks/fidelity_batch_escort.py --seeds 48 [--variant hard] [--method nsb]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs import escort_v0  # noqa: E402


def batched_outcomes(S, variant="thesis", method="nsb", steps=None, **kwargs):
    """Seeds 0..S-1 on one batch and on singles, with the expert ``method``.

    Returns ``{"batch": {...}, "single": {...}}``, each with ``"contact"`` (the seeds with any
    contact during the episode) and ``"success"`` (the seeds whose success flag holds after the
    last step), and ``"steps"``: the episode length run (``steps``, default the whole episode).
    """
    venv = escort_v0.VectorEnv(num_envs=S, variant=variant, **kwargs)
    venv.reset(seed=0)
    steps = venv.config.max_steps if steps is None else int(steps)
    for _ in range(steps):
        _, _, _, _, info = venv.step(venv.expert_action(method))
    batch = {"contact": [int(b) for b in np.flatnonzero(info["collisions"] > 0)],
             "success": [int(b) for b in np.flatnonzero(info["success"])]}
    single = {"contact": [], "success": []}
    for s in range(S):
        env = escort_v0.GymEnv(variant=variant, **kwargs)
        env.reset(seed=s)
        for _ in range(steps):
            _, _, _, _, i1 = env.step(env.expert_action(method))
        if i1["collisions"] > 0:
            single["contact"].append(s)
        if i1["success"]:
            single["success"].append(s)
    return {"batch": batch, "single": single, "steps": steps}


def main(argv=None):
    """Print the contact and success counts and seeds of the batch and of the singles."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=48)
    ap.add_argument("--variant", default="thesis", choices=["thesis", "static", "hard"])
    ap.add_argument("--method", default="nsb", choices=["nsb", "layered", "motor_schema"])
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    out = batched_outcomes(args.seeds, args.variant, args.method)
    dt = time.perf_counter() - t0
    print(f"escort ({args.variant}), {args.method} expert, seeds 0..{args.seeds - 1}, "
          f"{out['steps']} steps ({dt:.1f} s)\n")
    print(f"{'':8s} {'contact':>8s} {'success':>8s}   seeds with a contact | with success")
    for k in ("batch", "single"):
        o = out[k]
        print(f"{k:8s} {len(o['contact']):8d} {len(o['success']):8d}   {o['contact']} | "
              f"{o['success']}")
    c = set(out["batch"]["contact"]) ^ set(out["single"]["contact"])
    s = set(out["batch"]["success"]) ^ set(out["single"]["success"])
    print(f"\nseeds that differ: contact {sorted(c)}, success {sorted(s)}")


if __name__ == "__main__":
    main()
