"""The NSB expert under model errors it does not model (issue 14, item 2): the gap to the ideal.

    python benchmarks/model_errors.py [--seeds 16] [--missions ...] [--drift 0.05 0.1] [--spread 0.3]
        [--lag 0.3] [--delay 2]

For every ground mission (its default variant) runs the NSB expert on ``--seeds`` seeds (one
batched env, env b seeded b) for a whole episode, ideal and with each model error:

* ``drift_speed`` (m/s): a current in a direction drawn per episode (``drift_period=None``);
* ``gain_spread``: per-robot actuator gains drawn per episode in [1 - s, 1 + s];
* ``velocity_lag`` (s) with ``--delay`` steps of ``command_delay``: the actuator lag;

and prints the return (mean and the 95 % half-width over seeds), the mean over the episode of
the task errors below the obstacle task (their sum, m), the success rate at the end, the median
time to the first success and the contacts. The gap columns are paired differences to the
ideal run (same seeds, same starts): a learned correction has room where they are large.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.registry import load  # noqa: E402

GROUND = ("barycenter_variance", "rigid_formation", "circular_formation", "escort")


def run(mission, seeds, **kw):
    env = load(mission).VectorEnv(num_envs=seeds, **kw)
    env.reset(seed=0)
    T = env.config.max_steps
    ret = np.zeros(seeds)
    err = np.zeros(seeds)
    t_first = np.full(seeds, np.nan)
    contacts = np.zeros(seeds)
    for k in range(T):
        _, r, _, _, info = env.step(env.expert_action())
        if k == T - 1:
            break  # the next-step autoreset: the last info is of the reset
        ret += r
        e = info["task_errors"]
        err += sum(v for name, v in e.items() if name != "obstacle")
        new = info["success"] & np.isnan(t_first)
        t_first[new] = info["sim_time"][new]
        contacts = info["collisions"]
        last_success = info["success"]
    return ret, err / (T - 1), last_success, t_first, contacts


def _ci(x):
    return 1.96 * x.std(ddof=1) / np.sqrt(len(x)) if len(x) > 1 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--missions", nargs="+", default=list(GROUND))
    ap.add_argument("--drift", type=float, nargs="*", default=[0.05, 0.1])
    ap.add_argument("--spread", type=float, nargs="*", default=[0.3])
    ap.add_argument("--lag", type=float, nargs="+", default=[0.3],
                    help="velocity_lag time constants (s), each with --delay steps of delay")
    ap.add_argument("--delay", type=int, default=2, help="command_delay with each --lag")
    args = ap.parse_args()
    print(f"NSB expert, seeds 0..{args.seeds - 1}, each mission's default variant")
    print("| mission | model error | return | gap in return | mean task error (m) | gap in error "
          "(m) | success at the end | median time to success (s) | contacts (mean) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for mission in args.missions:
        base = run(mission, args.seeds)
        cases = [("ideal", {})] + [(f"drift {d} m/s", {"drift_speed": d}) for d in args.drift] + \
            [(f"gain spread {s}", {"gain_spread": s}) for s in args.spread] + \
            [(f"lag {t} s + {args.delay} steps", {"velocity_lag": t, "command_delay": args.delay})
             for t in args.lag]
        for name, kw in cases:
            ret, err, ok, t1, c = base if not kw else run(mission, args.seeds, **kw)
            dr, de = ret - base[0], err - base[1]
            med = np.nanmedian(t1) if np.isfinite(t1).any() else float("nan")
            print(f"| {mission} | {name} | {ret.mean():.1f} +- {_ci(ret):.1f} | "
                  f"{dr.mean():+.1f} +- {_ci(dr):.1f} | {err.mean():.4f} | {de.mean():+.4f} | "
                  f"{ok.mean():.0%} | {med:.1f} | {c.mean():.2f} |", flush=True)


if __name__ == "__main__":
    main()
