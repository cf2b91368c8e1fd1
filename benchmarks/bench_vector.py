"""Benchmark: agent-steps per second of batched environments, B = 1 ... 1024 environments.

One markdown table of agent-steps/s (environment steps/s x robots per environment) at 6-7 robots
per environment, one row per number of environments B, columns:

1. ``native batched (NSB expert)``: the package's own batched env,
   ``gymnasium.make_vec(ID, num_envs=B, vectorization_mode="vector_entry_point")``, stepping
   ``venv.unwrapped.expert_action("nsb")`` (shape (B, 2 n)) every step; ``n/a`` (with a footnote)
   while the id has no ``vector_entry_point`` or building / stepping it fails.
2. ``SyncVectorEnv of single envs (NSB expert)``: ``gymnasium.vector.SyncVectorEnv`` of B
   ``gym.make(ID)``, the expert action computed env by env (what a user does today).
3. ``VMAS navigation (random actions)``: VMAS (proroklab) on CPU, scenario "navigation", 7 agents,
   continuous actions, ``env.get_random_action`` per agent every step (torch's default threads).
4. ``bare Pymunk floor``: one ``pymunk.Space`` of B x 7 discs (radius 0.04 m, mass 0.08 kg) far
   apart (they never touch), gravity 0, 10 iterations, collision_slop 0.5 mm; per control step
   the velocities of all bodies written with ``pymunk.batch.set_space_bodies`` before each of the
   10 sub-steps of 0.01 s and all bodies read once with ``pymunk.batch.get_space_bodies``.

Then a table of ratios (native / SyncVectorEnv, native / VMAS, floor / native) against the goals:
native >= 10x SyncVectorEnv at B=256, >= 2x VMAS at B=256, within 3x of the floor.

Every rate is the best of ``--repeats`` back-to-back timing windows after a warm-up. The steps of
a window are chosen per cell from the warm-up so that a window lasts about ``--window`` seconds
(at most ``--steps``, at least ``--min-steps``): large B times fewer steps; the steps used are
printed under the tables.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_vector.py [--B 1 16 64 256 1024]
[--steps 200] [--repeats 3] [--mission barycenter_variance] [--skip-vmas]``
"""

from __future__ import annotations

import argparse
import gc
import os
import shlex
import sys
import time

import numpy as np

N_VMAS = 7  # agents per VMAS navigation env
N_FLOOR = 7  # discs per environment of the bare-Pymunk floor
GOAL_B = 256  # the B at which the speed-up goals are checked
GOAL_SYNC, GOAL_VMAS, GOAL_FLOOR = 10.0, 2.0, 3.0


# ---------------------------------------------------------------------- timing
def _steps_for(step, args):
    """Warm up ``step`` (at least ``--warmup`` calls and 0.5 s, or ``--steps`` calls) and return
    how many calls make a window of about ``args.window`` s."""
    step()  # first call: lazy allocations, caches
    t0 = time.perf_counter()
    k = 0
    while True:
        step()
        k += 1
        dt = time.perf_counter() - t0
        if k >= args.warmup and (dt >= max(0.5, 0.3 * args.window) or k >= args.steps):
            break
    per = dt / k
    return int(max(args.min_steps, min(args.steps, round(args.window / per))))


def _best_rate(step, args):
    """(best steps/s of ``--repeats`` windows, steps per window) of ``step()``."""
    steps = _steps_for(step, args)
    best = 0.0
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        best = max(best, steps / (time.perf_counter() - t0))
    return best, steps


# ---------------------------------------------------------------------- columns
def bench_native(gid, B, args, kwargs):
    """Agent-steps/s of the native batched env, or raise (the caller prints ``n/a``)."""
    import gymnasium as gym

    spec = gym.spec(gid)
    if spec.vector_entry_point is None:
        raise LookupError(f"`{gid}` is registered without a `vector_entry_point`")
    venv = gym.make_vec(gid, num_envs=B, vectorization_mode="vector_entry_point", **kwargs)
    try:
        venv.reset(seed=0)
        n = int(venv.single_action_space.shape[0]) // 2
        base = venv.unwrapped
        a = np.asarray(base.expert_action("nsb"))
        if a.shape != (B, 2 * n):
            raise ValueError(f"expert_action('nsb') has shape {a.shape}, expected {(B, 2 * n)}")

        def step():
            venv.step(base.expert_action("nsb"))

        rate, steps = _best_rate(step, args)
    finally:
        venv.close()
    return rate * B * n, steps, n


def bench_sync(gid, B, args, kwargs):
    """Agent-steps/s of a SyncVectorEnv of B single envs, expert computed env by env."""
    import gymnasium as gym

    venv = gym.vector.SyncVectorEnv([lambda: gym.make(gid, **kwargs)] * B)
    try:
        venv.reset(seed=0)
        envs = [e.unwrapped for e in venv.envs]
        n = envs[0].n_robots

        def step():
            venv.step(np.stack([e.expert_action("nsb") for e in envs]))

        rate, steps = _best_rate(step, args)
    finally:
        venv.close()
    return rate * B * n, steps, n


def bench_vmas(B, args):
    """Agent-steps/s of VMAS navigation with random actions on the CPU."""
    import vmas

    env = vmas.make_env("navigation", num_envs=B, device="cpu", continuous_actions=True,
                        n_agents=N_VMAS, seed=0)
    env.reset()
    agents = env.agents

    def step():
        env.step([env.get_random_action(ag) for ag in agents])

    rate, steps = _best_rate(step, args)
    return rate * B * N_VMAS, steps, N_VMAS


def bench_floor(B, args):
    """Agent-steps/s of the bare-Pymunk floor: B * 7 free discs, velocities set every sub-step."""
    import pymunk
    import pymunk.batch as pb

    n = B * N_FLOOR
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.iterations = 10
    space.collision_slop = 5e-4
    r, m, spacing = 0.04, 0.08, 0.3
    side = int(np.ceil(np.sqrt(n)))
    for i in range(n):
        body = pymunk.Body(m, pymunk.moment_for_circle(m, 0.0, r))
        body.position = (spacing * (i % side), spacing * (i // side))
        space.add(body, pymunk.Circle(body, r))
    vel_fields = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
    read_fields = (pb.BodyFields.BODY_ID | pb.BodyFields.ANGLE | pb.BodyFields.POSITION
                   | pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY)
    read_stride = pb.get_body_layout(read_fields).float_stride
    vel_stride = pb.get_body_layout(vel_fields).float_stride
    # velocities alternate in sign from one control step to the next: each disc oscillates by at
    # most 0.4 m/s * 0.1 s = 4 cm about its start, so discs 0.3 m apart never touch
    base = np.random.default_rng(0).uniform(-0.4, 0.4, (n, 2))
    rec = np.zeros((n, vel_stride))
    wbuf = pb.Buffer()
    wbuf.set_float_buf(rec.reshape(-1))  # the buffer reads rec's memory (as the package's World)
    rbuf = pb.Buffer()
    sign = [1.0]

    def step():
        rbuf.clear()
        pb.get_space_bodies(space, read_fields, rbuf)
        np.frombuffer(rbuf.float_buf(), dtype=np.float64).reshape(-1, read_stride)
        sign[0] = -sign[0]
        np.multiply(base, sign[0], out=rec[:, 0:2])
        for _ in range(10):
            pb.set_space_bodies(space, vel_fields, wbuf)
            space.step(0.01)

    rate, steps = _best_rate(step, args)
    return rate * B * N_FLOOR, steps, N_FLOOR


# ---------------------------------------------------------------------- report
def _version(mod):
    try:
        return __import__(mod).__version__
    except Exception:  # noqa: BLE001 - not installed or broken: reported as such
        return "not installed"


def _command():
    env = [f"{k}={os.environ[k]}" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                              "MKL_NUM_THREADS") if k in os.environ]
    return " ".join(env + [shlex.quote(sys.executable)] + [shlex.quote(a) for a in sys.argv])


def _fmt(x):
    return f"{x:,.0f}" if isinstance(x, float) else x


def _ratio(a, b):
    return a / b if isinstance(a, float) and isinstance(b, float) and b > 0 else None


def main():
    from nsb_gym.envs.registry import MISSIONS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--B", type=int, nargs="+", default=[1, 16, 64, 256, 1024],
                    help="numbers of environments (one row each)")
    ap.add_argument("--steps", type=int, default=200, help="most control steps per timing window")
    ap.add_argument("--min-steps", type=int, default=3, help="fewest control steps per window")
    ap.add_argument("--window", type=float, default=1.5, help="target seconds per timing window")
    ap.add_argument("--warmup", type=int, default=3, help="fewest warm-up steps per cell")
    ap.add_argument("--repeats", type=int, default=3, help="timing windows per cell (best kept)")
    ap.add_argument("--mission", choices=sorted(MISSIONS), default="barycenter_variance")
    ap.add_argument("--n-robots", type=int, default=None,
                    help="robots per env of the nsb_gym columns (default: the mission's own)")
    ap.add_argument("--skip-vmas", action="store_true", help="leave the VMAS column out")
    args = ap.parse_args()

    import gymnasium
    import pymunk
    import torch

    import nsb_gym  # noqa: F401 - registers the ids

    gid = MISSIONS[args.mission]
    kwargs = {} if args.n_robots is None else {"n_robots": args.n_robots}
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    print(f"command: `{_command()}`")
    print(f"cores: {os.cpu_count()} (usable by this process: {affinity}); "
          f"torch threads: {torch.get_num_threads()}")
    print(f"numpy {np.__version__}, pymunk {pymunk.version}, torch {torch.__version__}, "
          f"vmas {_version('vmas')}, gymnasium {gymnasium.__version__}, python "
          f"{sys.version.split()[0]}")
    print(f"mission: {args.mission} (`{gid}`); best of {args.repeats} windows of ~{args.window} s "
          f"after a warm-up")
    print()

    cols = ["native", "sync", "vmas", "floor"]
    results = {}  # (col, B) -> (agent-steps/s or "n/a", steps per window, robots per env)
    notes = []
    native_reason = None
    vmas_reason = "skipped (`--skip-vmas`)" if args.skip_vmas else None
    if vmas_reason is None:
        try:
            import vmas  # noqa: F401
        except ImportError as e:
            vmas_reason = f"not installed ({e}); `pip install nsb-gym[bench]`"

    for B in args.B:
        for col in cols:
            if col == "native" and native_reason is not None:
                results[col, B] = ("n/a", None, None)
                continue
            if col == "vmas" and vmas_reason is not None:
                results[col, B] = ("skipped" if args.skip_vmas else "n/a", None, None)
                continue
            try:
                if col == "native":
                    out = bench_native(gid, B, args, kwargs)
                elif col == "sync":
                    out = bench_sync(gid, B, args, kwargs)
                elif col == "vmas":
                    out = bench_vmas(B, args)
                else:
                    out = bench_floor(B, args)
                results[col, B] = out
            except Exception as e:  # noqa: BLE001 - a missing / failing column is reported
                msg = f"{type(e).__name__}: {e}"
                if col == "native":
                    native_reason = msg
                else:
                    notes.append(f"{col} at B={B} failed: {msg}")
                results[col, B] = ("n/a", None, None)
            gc.collect()
        print(f"  ... B={B} done", file=sys.stderr, flush=True)

    def n_of(col):
        ns = {results[col, B][2] for B in args.B if results[col, B][2] is not None}
        return "/".join(map(str, sorted(ns))) if ns else "?"

    n_mission = n_of("sync")
    head = [f"native batched (NSB expert){' [1]' if native_reason else ''}",
            "SyncVectorEnv of single envs (NSB expert)",
            f"VMAS navigation (random actions){' [2]' if vmas_reason else ''}",
            "bare Pymunk floor"]
    print(f"Agent-steps/s (env steps/s x robots per env): {args.mission} N={n_mission} for the "
          f"nsb_gym columns, VMAS N={N_VMAS}, floor {N_FLOOR} discs per env")
    print()
    print("| B | " + " | ".join(head) + " |")
    print("|---:|" + "---:|" * len(head))
    for B in args.B:
        print(f"| {B} | " + " | ".join(_fmt(results[c, B][0]) for c in cols) + " |")
    print()
    if native_reason:
        print(f"[1] n/a: the native batched env is not available: {native_reason}")
    if vmas_reason:
        print(f"[2] {vmas_reason}")
    for note in notes:
        print(f"note: {note}")
    print("steps per timing window (chosen from the warm-up, ~%.1f s per window): " % args.window
          + "; ".join(f"B={B}: " + ", ".join(f"{c} {results[c, B][1]}" for c in cols
                                              if results[c, B][1] is not None)
                      for B in args.B))
    print()

    print("| B | native / SyncVectorEnv | native / VMAS | floor / native |")
    print("|---:|---:|---:|---:|")
    goal_vals = {}
    for B in args.B:
        nat, syn, vm, fl = (results[c, B][0] for c in cols)
        rs = (_ratio(nat, syn), _ratio(nat, vm), _ratio(fl, nat))
        if B == GOAL_B:
            goal_vals = dict(zip(("sync", "vmas", "floor"), rs, strict=True))
        print(f"| {B} | " + " | ".join("n/a" if r is None else f"{r:.2f}x" for r in rs) + " |")
    print()

    def verdict(key, ok):
        v = goal_vals.get(key)
        if GOAL_B not in args.B:
            return f"not measured (B={GOAL_B} not in --B)"
        if v is None:
            return "n/a"
        return f"{v:.2f}x, {'met' if ok(v) else 'NOT met'}"

    print("goals:")
    print(f"- native >= {GOAL_SYNC:g}x SyncVectorEnv at B={GOAL_B}: "
          f"{verdict('sync', lambda v: v >= GOAL_SYNC)}")
    print(f"- native >= {GOAL_VMAS:g}x VMAS at B={GOAL_B} (N={N_VMAS}, agent-steps): "
          f"{verdict('vmas', lambda v: v >= GOAL_VMAS)}")
    print(f"- native within {GOAL_FLOOR:g}x of the bare Pymunk floor (floor / native <= "
          f"{GOAL_FLOOR:g}) at B={GOAL_B}: {verdict('floor', lambda v: v <= GOAL_FLOOR)}")


if __name__ == "__main__":
    main()
