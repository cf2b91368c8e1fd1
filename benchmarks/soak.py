"""Soak: many steps with resets, the process's resident memory printed at the start, middle and
end (issue 11: memory must stay flat over 10^5 resets).

    python benchmarks/soak.py --steps 100000 --episode 10 [--mission rigid_formation] [--batched 16]

Each episode is ``--episode`` control steps with the NSB expert, then a reset, so 10^5 steps of
10-step episodes make 10^4 resets. RSS is read from /proc/self/status (VmRSS) after a garbage
collection; the first half includes one-time allocations, the second half is the steady growth.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.registry import load  # noqa: E402


def rss_kb() -> int:
    """Resident set size of this process, kB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1


def main(argv=None):
    """Run the soak and print one table row per checkpoint."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="rigid_formation")
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--episode", type=int, default=10, help="control steps per episode")
    ap.add_argument("--batched", type=int, default=0, help="B > 0: the native batched env")
    args = ap.parse_args(argv)
    mod = load(args.mission)
    if args.batched:
        env = mod.VectorEnv(num_envs=args.batched)
        step = lambda: env.step(env.expert_action())  # noqa: E731
    else:
        env = mod.GymEnv()
        step = lambda: env.step(env.expert_action())  # noqa: E731
    kind = f"native batched, B = {args.batched}" if args.batched else "single Gymnasium env"
    print(f"{args.mission}, {kind}: {args.steps} steps, a reset every {args.episode} steps\n")
    print("| steps | resets | RSS (MB) | growth since the previous row (kB per reset) |")
    print("|---:|---:|---:|---:|")
    marks = {0, args.steps // 2, args.steps}
    resets, t0, prev = 0, time.perf_counter(), None
    for k in range(args.steps + 1):
        if k % args.episode == 0:
            env.reset(seed=resets)
            resets += 1
        if k in marks:
            gc.collect()
            r = rss_kb()
            per = "" if prev is None else f"{(r - prev[0]) / max(resets - prev[1], 1):.2f}"
            prev = (r, resets)
            print(f"| {k} | {resets} | {r / 1024:.1f} | {per} |", flush=True)
        if k < args.steps:
            step()
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
