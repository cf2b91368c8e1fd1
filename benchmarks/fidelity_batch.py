"""Outcomes of the NSB expert on the native batched env against the single envs, over many seeds.

With contacts the batch's shared Pymunk space may solve an env's collision pairs in another order
than a lone ``World`` (and without contacts the envs' offsets round positions by ~1e-15 m, which
the crossings of mission 2 amplify), so trajectories are not compared here: only the outcomes.
For seeds 0..S-1, one batch of S envs (``reset(seed=0)``: env i seeded i) and S single
``GymEnv`` runs, both to the end of the episode: the seeds with a contact (any kind) and the
seeds that succeed at the end.

    python benchmarks/fidelity_batch.py --seeds 8                       # rigid_formation "open"
    python benchmarks/fidelity_batch.py --seeds 16 --variant hard --literal
    python benchmarks/fidelity_batch.py --mission escort --variant thesis --seeds 48

(``benchmarks/fidelity_batch_circular.py`` adds mission 3's swap steps.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.registry import load  # noqa: E402

__all__ = ["batched_outcomes"]


def _single(mod, seed, method, kwargs):
    env = mod.GymEnv(**kwargs)
    env.reset(seed=seed)
    trunc = term = False
    while not (trunc or term):
        _, _, term, trunc, info = env.step(env.expert_action(method))
    return info["collisions"] > 0, bool(info["success"])


def batched_outcomes(S: int, mission: str = "rigid_formation", method: str = "nsb",
                     **kwargs) -> dict:
    """Run the ``method`` expert over seeds 0..S-1 on one batch of S envs and on S singles.

    Args:
        S: number of seeds (and envs in the batch).
        mission: registry name of a mission whose module has a ``VectorEnv``.
        method: expert method ("nsb", "layered", "motor_schema").
        **kwargs: the mission config (``variant``, ``LITERAL_OBSTACLE_RULE``, ...).

    Returns:
        ``{"batch": {...}, "single": {...}}``, each with ``"contact"`` and ``"success"`` (the
        sorted seeds with a contact during the episode, and those successful at its end) and
        ``"seconds"`` (wall time).
    """
    mod = load(mission)
    t = time.perf_counter()
    venv = mod.VectorEnv(num_envs=S, **kwargs)
    venv.reset(seed=0)
    for _ in range(venv.config.max_steps):
        _, _, term, trunc, info = venv.step(venv.expert_action(method))
        assert not term.any()
    assert trunc.all()
    batch = {"contact": np.flatnonzero(info["collisions"] > 0).tolist(),
             "success": np.flatnonzero(info["success"]).tolist(),
             "seconds": time.perf_counter() - t}
    t = time.perf_counter()
    rows = [_single(mod, s, method, kwargs) for s in range(S)]
    single = {"contact": [s for s, r in enumerate(rows) if r[0]],
              "success": [s for s, r in enumerate(rows) if r[1]],
              "seconds": time.perf_counter() - t}
    return {"batch": batch, "single": single}


def main(argv=None):
    """Print the outcomes of both runs and the seeds where they differ."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="rigid_formation")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--method", default="nsb")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--literal", action="store_true",
                    help="the thesis' literal obstacle rule (the mission's LITERAL_OBSTACLE_RULE)")
    args = ap.parse_args(argv)
    kw = {} if args.variant is None else {"variant": args.variant}
    if args.literal:
        import importlib

        kw.update(importlib.import_module(f"nsb_gym.envs.missions.{args.mission}")
                  .LITERAL_OBSTACLE_RULE)
    out = batched_outcomes(args.seeds, args.mission, args.method, **kw)
    print(f"{args.mission} ({args.variant or 'default variant'}"
          f"{', literal rule' if args.literal else ''}), {args.method} expert, "
          f"seeds 0..{args.seeds - 1}\n")
    print("| run | seeds with a contact | success at the end | wall time (s) |")
    print("|---|---:|---:|---:|")
    for k in ("batch", "single"):
        r = out[k]
        print(f"| {k} | {len(r['contact'])} | {len(r['success'])} | {r['seconds']:.1f} |")
    for key in ("contact", "success"):
        diff = sorted(set(out["batch"][key]) ^ set(out["single"][key]))
        print(f"\nseeds whose {key} differs: {diff}")


if __name__ == "__main__":
    main()
