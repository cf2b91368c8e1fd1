"""Benchmark: NSB compose of [ObstacleAvoidance, Barycenter, AxisVariance, RigidFormation].

Compares the O(n) closed forms of ``nsb_gym.controllers`` with a dense reference built from
``jacobian()`` and ``np.linalg.pinv`` (where the (2n)^2 matrices fit), and prints a table of the
time per compose, the speed-up and the largest difference. Geometry: robots on a jittered grid with
0.3 m spacing, 20 point obstacles and 4 segments, safe distance 0.2 m, activation range 0.25 m, so
a realistic share of robots has an active obstacle row.

Run: ``python benchmarks/bench_nsb.py [--sizes 6 10 100 1000 10000] [--no-robots]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nsb_gym.controllers import AxisVariance, Barycenter, ObstacleAvoidance, RigidFormation, compose


def make_problem(n: int, seed: int = 0, avoid_robots: bool = True):
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    p = grid * 0.3 + rng.normal(0.0, 0.04, (n, 2))
    span = side * 0.3
    pts = rng.uniform(0, span, (20, 2))
    seg = rng.uniform(0, span, (4, 2, 2))
    obst = ObstacleAvoidance(points=pts, segments=seg, safe_distance=0.2, activation_range=0.25,
                             avoid_robots=avoid_robots, gain=0.5)
    offsets = rng.normal(0, 0.5, (n, 2))
    offsets -= offsets.mean(0)
    stack = [
        (obst, None),
        (Barycenter(gain=1.0), p.mean(0) + 0.3),
        (AxisVariance(gain=1.0), np.array([0.5, 0.4]) * span**2 / 12),
        (RigidFormation(gain=1.0), offsets.reshape(-1)),
    ]
    return p, stack


def dense_compose(p, stack):
    """Reference (3.7) with dense Jacobians and np.linalg.pinv."""
    n = p.shape[0]
    v = np.zeros(2 * n)
    for task, sd, *_ in reversed(stack):
        J = task.jacobian(p)
        if J.shape[0] == 0:
            continue
        sig = task.value(p)
        sdv = np.full(sig.shape, task.safe_distance) if sd is None else np.broadcast_to(sd, sig.shape)
        Jp = np.linalg.pinv(J)
        vi = Jp @ (task.gain * (sdv - sig))
        v = vi + v - Jp @ (J @ v)
    return v.reshape(n, 2)


def timeit(fn, min_time=0.3):
    fn()
    reps, t0 = 0, time.perf_counter()
    while True:
        fn()
        reps += 1
        el = time.perf_counter() - t0
        if el > min_time and reps >= 3:
            return el / reps


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[6, 10, 100, 1000, 10000])
    ap.add_argument("--dense-max", type=int, default=1000, help="largest n for the dense reference")
    ap.add_argument("--no-robots", action="store_true", help="static obstacles only")
    args = ap.parse_args()
    print(f"| n | active obstacle rows | compose (ms) | dense pinv (ms) | speed-up | max |diff| (m/s) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n in args.sizes:
        p, stack = make_problem(n, avoid_robots=not args.no_robots)
        m = stack[0][0].active(p).size
        t_fast = timeit(lambda: compose(p, stack))
        if n <= args.dense_max:
            t_dense = timeit(lambda: dense_compose(p, stack), min_time=0.0)
            diff = np.abs(compose(p, stack) - dense_compose(p, stack)).max()
            extra = f"{t_dense * 1e3:.1f} | {t_dense / t_fast:.0f}x | {diff:.1e}"
        else:
            extra = "n/a | n/a | n/a"
        print(f"| {n} | {m} | {t_fast * 1e3:.3f} | {extra} |")


if __name__ == "__main__":
    main()
