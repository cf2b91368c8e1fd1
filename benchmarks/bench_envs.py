"""Benchmark: environment steps per second, NSB expert vs random actions, beside MPE2.

For every mission at the thesis' robot count, and for mission 1 at 50, 200 and 1000 robots, times
``parallel_env.step`` with (a) the NSB expert computed every step and (b) random actions; if
``mpe2`` is installed, ``simple_spread_v3`` (continuous actions) at the same agent counts in the
same run; and two bare-Pymunk floors with the same circles and 10 sub-steps: the issue's (bodies
read and velocities set through ``pymunk.batch`` once per control step) and the one our drive
model needs (velocities set every sub-step, as the unicycle turns within the period).

The simulated-seconds column is the NSB-expert rate times the control period (0.1 s for the ground
missions, 1 s for the vessel fleet). The batched rates of every mission are in ``bench_vector.py``.

Every rate is the best of ``--repeats`` back-to-back timing windows of ``--steps`` steps (the
machine is shared, so the best window is the least disturbed one). The last columns are the
issue's bare-Pymunk floor over the NSB-expert rate (the goal: at most 5), the same for the
per-sub-step floor, and the NSB-expert rate over MPE2's.

Run: ``python benchmarks/bench_envs.py [--steps 300] [--repeats 5] [--sizes 50 200 1000]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from nsb_gym.envs.registry import MISSIONS, load


def _best_rate(step, steps, repeats):
    """Steps per second of ``step()``, the best of ``repeats`` windows of ``steps`` calls."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        best = max(best, steps / (time.perf_counter() - t0))
    return best


def bench_env(mission, n, expert, steps, repeats=1):
    mod = load(mission)
    kw = {} if n is None else {"n_robots": n}
    env = mod.parallel_env(duration=1e6, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    n_robots = env.n_robots
    agents = list(env.agents)

    def act():
        if expert:
            return env.expert_actions("nsb")
        a = rng.uniform(-1, 1, (n_robots, 2)).astype(np.float32)
        return {ag: a[i] for i, ag in enumerate(agents)}

    for _ in range(5):
        env.step(act())
    return n_robots, _best_rate(lambda: env.step(act()), steps, repeats), env.dt


def bench_mpe(n, steps, repeats=1):
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    env = simple_spread_v3.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    sp = {a: env.action_space(a) for a in env.agents}
    for a, s in sp.items():
        s.seed(0)
    return _best_rate(lambda: env.step({a: s.sample() for a, s in sp.items()}), steps, repeats)


def bench_pymunk(n, steps, repeats=1, every_substep=True):
    import pymunk
    import pymunk.batch as pb

    space = pymunk.Space()
    space.collision_slop = 5e-4
    side = int(np.ceil(np.sqrt(n)))
    for i in range(n):
        b = pymunk.Body(0.08, 1e-4)
        b.position = (0.3 * (i % side), 0.3 * (i // side))
        space.add(b, pymunk.Circle(b, 0.04))
    fields = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
    buf = pb.Buffer()
    rng = np.random.default_rng(0)

    read = pb.BodyFields.POSITION | pb.BodyFields.ANGLE | fields

    def step_once():
        buf.clear()
        pb.get_space_bodies(space, read, buf)  # positions, angles and velocities, once
        np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 6)
        v = rng.uniform(-0.4, 0.4, (n, 3))
        v[:, 2] = 0
        out = pb.Buffer()
        out.set_float_buf(v.reshape(-1))
        pb.set_space_bodies(space, fields, out)
        for _ in range(10):
            space.step(0.01)

    def step():
        v = rng.uniform(-0.4, 0.4, (n, 3))
        v[:, 2] = 0
        for _ in range(10):
            buf.clear()
            pb.get_space_bodies(space, fields, buf)
            rec = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 3).copy()
            rec[:n] = v
            out = pb.Buffer()
            out.set_float_buf(rec.reshape(-1))
            pb.set_space_bodies(space, fields, out)
            space.step(0.01)

    return _best_rate(step if every_substep else step_once, steps, repeats)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3, help="timing windows per rate (best kept)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000])
    args = ap.parse_args()
    rows = [(m, None) for m in MISSIONS] + [("barycenter_variance", n) for n in args.sizes]
    print("| mission | robots | NSB expert (steps/s) | NSB expert (sim s / wall s) | random (steps/s) | MPE2 simple_spread (steps/s) "
          "| bare Pymunk, issue's floor (steps/s) | bare Pymunk, set every sub-step (steps/s) "
          "| floor / NSB | sub-step floor / NSB | NSB / MPE2 |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    reps = args.repeats
    for mission, n in rows:
        steps = args.steps if (n or 6) <= 200 else max(20, args.steps // 10)
        n_r, sps_e, dt = bench_env(mission, n, True, steps, reps)
        _, sps_r, _ = bench_env(mission, n, False, steps, reps)
        mpe = bench_mpe(n_r, max(10, steps // (1 + n_r // 10)), reps if n_r <= 200 else 1)
        floor = bench_pymunk(n_r, steps, reps, every_substep=False)
        sub = bench_pymunk(n_r, steps, reps)
        mpe_s = f"{mpe:.0f}" if mpe is not None else "not installed"
        vs_mpe = f"{sps_e / mpe:.1f}x" if mpe else "n/a"
        print(f"| {mission} | {n_r} | {sps_e:.0f} | {sps_e * dt:.0f} | {sps_r:.0f} | {mpe_s} | {floor:.0f} | {sub:.0f} | "
              f"{floor / sps_e:.1f} | {sub / sps_e:.1f} | {vs_mpe} |", flush=True)


if __name__ == "__main__":
    main()
