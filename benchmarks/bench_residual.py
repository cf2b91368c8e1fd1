"""Cost of the residual machinery: the augmented null projector and the wrapped env step.

    python benchmarks/bench_residual.py [--repeats R]

Table 1: :func:`nsb_gym.controllers.projection.null_projector` + ``project`` for the escort's
protected tasks [ObstacleAvoidance (robots and 10 points), Barycenter, Circle] at n robots, against
the dense reference ``(I - pinv(J_A) J_A) v`` (where it fits), with the largest difference.
Table 2: Gymnasium ``step`` rate of each mission's "hard" variant, raw (NSB expert action) and
under ``ResidualNSB`` (zero residual: expert + projection + report).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _best(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def bench_projector(repeats):
    from nsb_gym.controllers import Barycenter, Circle, ObstacleAvoidance
    from nsb_gym.controllers.projection import augmented_jacobian, null_projector

    rows = []
    for n in (6, 50, 200, 1000, 5000):
        rng = np.random.default_rng(n)
        side = 0.25 * np.sqrt(n)
        p = rng.uniform(0, side, (n, 2))
        tasks = [ObstacleAvoidance(points=rng.uniform(0, side, (10, 2)), safe_distance=0.2,
                                   activation_range=0.25),
                 Barycenter(), Circle(center=(side / 2, side / 2))]
        v = rng.normal(size=(n, 2))
        out = null_projector(p, tasks).project(v)
        t = _best(lambda: null_projector(p, tasks).project(v), repeats)
        dense_t, diff = np.nan, np.nan
        if n <= 200:
            J = augmented_jacobian(p, tasks).toarray()

            def dense():
                return (v.reshape(-1) - np.linalg.pinv(J, rcond=1e-9) @ (J @ v.reshape(-1)))

            dense_t = _best(dense, max(1, repeats // 5))
            diff = float(np.abs(dense() - out.reshape(-1)).max())
        m = tasks[0].value(p).shape[0]
        rows.append((n, m, t * 1e3, dense_t * 1e3, dense_t / t, diff))
    print("| n | active obstacle rows | projector (ms) | dense pinv (ms) | speed-up | max diff |")
    print("|---:|---:|---:|---:|---:|---:|")
    for n, m, t, d, s, diff in rows:
        dd = "n/a" if np.isnan(d) else f"{d:.2f}"
        ss = "n/a" if np.isnan(s) else (f"{s:.1f}x" if s < 10 else f"{s:.0f}x")
        df = "n/a" if np.isnan(diff) else f"{diff:.1e}"
        print(f"| {n} | {m} | {t:.3f} | {dd} | {ss} | {df} |")


def bench_steps(steps):
    import gymnasium as gym

    import nsb_gym  # noqa: F401
    from nsb_gym.envs.registry import MISSIONS
    from nsb_gym.wrappers import ResidualNSB

    print()
    print("| mission (hard) | robots | raw env + NSB expert (steps/s) | ResidualNSB, zero residual (steps/s) |")
    print("|---|---:|---:|---:|")
    for name, gid in MISSIONS.items():
        raw = gym.make(gid, variant="hard")
        raw.reset(seed=0)
        t = time.perf_counter()
        for _ in range(steps):
            raw.step(raw.unwrapped.expert_action())
        r1 = steps / (time.perf_counter() - t)
        wrapped = ResidualNSB(gym.make(gid, variant="hard"))
        wrapped.reset(seed=0)
        z = np.zeros(wrapped.action_space.shape, np.float32)
        t = time.perf_counter()
        for _ in range(steps):
            wrapped.step(z)
        r2 = steps / (time.perf_counter() - t)
        print(f"| {name} | {raw.unwrapped.n_robots} | {r1:.0f} | {r2:.0f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    bench_projector(args.repeats)
    bench_steps(args.steps)


if __name__ == "__main__":
    main()
