"""Mission 3 outcomes of the NSB expert on one batch of S envs against S single envs.

Where robots touch each other or the ball, the contact solver of the batch's one Pymunk space may
resolve contacts in another order than a single env's own space, so trajectories after a contact
may drift apart: this script compares outcomes, not trajectories. Per seed 0..S-1, for both
paths: any contact in the episode, the three swaps done, and the success flag at the end.

    python benchmarks/fidelity_batch_circular.py --seeds 48 [--variant hard]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs import circular_formation_v0 as mission  # noqa: E402


def _single(seed, steps, method, **kwargs):
    """One single-env episode: (contacts, swaps, success at the end, swap steps)."""
    env = mission.GymEnv(**kwargs)
    env.reset(seed=seed)
    sc = env.unwrapped.scenario
    swap_steps, info = [], None
    for k in range(steps):
        before = sc.swaps
        _, _, term, trunc, info = env.step(env.expert_action(method))
        if sc.swaps != before:
            swap_steps.append(k + 1)
        if term or trunc:
            break
    return info["collisions"], sc.swaps, bool(info["success"]), swap_steps


def _batch(S, steps, method, **kwargs):
    """One batch of S envs seeded 0..S-1: per env (contacts, swaps, success, swap steps)."""
    venv = mission.VectorEnv(num_envs=S, **kwargs)
    venv.reset(seed=0)
    sc = venv.scenario
    swap_steps = [[] for _ in range(S)]
    for k in range(steps):
        before = sc.swaps.copy()
        _, _, term, trunc, info = venv.step(venv.expert_action(method))
        for b in np.flatnonzero(sc.swaps != before):
            swap_steps[b].append(k + 1)
        if (term | trunc).all():  # every env ends together (same duration, never terminated)
            break
    return [(int(info["collisions"][b]), int(sc.swaps[b]), bool(info["success"][b]),
             swap_steps[b]) for b in range(S)]


def batched_outcomes(S: int, method: str = "nsb", steps: int | None = None, **kwargs) -> dict:
    """Outcomes of seeds 0..S-1 on one batch of S envs and on S single envs.

    Args:
        S: the number of seeds (the batch size).
        method: the expert method.
        steps: control steps per episode (None: the whole episode, ``duration / dt``).
        **kwargs: the mission config (e.g. ``variant="hard"``).

    Returns:
        ``{"batch": r, "single": r}``, each ``r`` a dict with the seeds with a contact
        (``"contact"``), with the three swaps done (``"swaps"``) and successful at the end
        (``"success"``) (sorted lists), the swap steps per seed (``"swap_steps"``) and the wall
        time (``"seconds"``).
    """
    if steps is None:
        cfg = mission.GymEnv(**kwargs).unwrapped.config
        steps = int(round(cfg.duration / cfg.dt))
    n_swaps = mission.GymEnv(**kwargs).unwrapped.config.n_swaps
    t = time.perf_counter()
    batch = _batch(S, steps, method, **kwargs)
    tb = time.perf_counter() - t
    t = time.perf_counter()
    single = [_single(s, steps, method, **kwargs) for s in range(S)]
    ts = time.perf_counter() - t

    def summary(rows, seconds):
        return {"contact": [s for s, r in enumerate(rows) if r[0] > 0],
                "swaps": [s for s, r in enumerate(rows) if r[1] >= n_swaps],
                "success": [s for s, r in enumerate(rows) if r[2]],
                "swap_steps": [r[3] for r in rows], "seconds": seconds}

    return {"batch": summary(batch, tb), "single": summary(single, ts)}


def main(argv=None):
    """Print one table row per path and the seeds whose outcomes differ."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", default="switching")
    ap.add_argument("--method", default="nsb")
    ap.add_argument("--seeds", type=int, default=48)
    args = ap.parse_args(argv)
    out = batched_outcomes(args.seeds, args.method, variant=args.variant)
    print(f"circular_formation ({args.variant}), {args.method} expert, seeds 0..{args.seeds - 1}\n")
    print("| path | seeds with a contact | three swaps | success at the end | wall time (s) |")
    print("|---|---:|---:|---:|---:|")
    for name in ("batch", "single"):
        r = out[name]
        print(f"| {name} | {len(r['contact'])} | {len(r['swaps'])} | {len(r['success'])} | "
              f"{r['seconds']:.1f} |")
    b, s = out["batch"], out["single"]
    diff = [k for k in range(args.seeds) if b["swap_steps"][k] != s["swap_steps"][k]]
    print(f"\nseeds with other swap steps: {diff}")
    for key in ("contact", "swaps", "success"):
        print(f"seeds differing in {key}: {sorted(set(b[key]) ^ set(s[key]))}")


if __name__ == "__main__":
    main()
