"""Escort (Mission 4) escape window: the perimeter task (4.20-4.23) against the sides task.

Runs the batched ``nsb_gym/Escort-v0`` (one env per seed) with the NSB expert and prints, for
each window task side by side and each event of the schedule (robot loss, return, pushes), the
largest side error max_i |s_i - l| after the event (mean and worst over the seeds), the time from
the event until every side is within ``--tol`` of l for good (until the next event or the end;
median and worst over the seeds that settle, and how many settle within ``--within`` s), and the
new contacts in that window.

    python benchmarks/escort_window.py --seeds 48 --window-task perimeter sides
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import gymnasium as gym  # noqa: E402

import nsb_gym  # noqa: E402,F401


def events_of(env):
    """(name, time s) of the scheduled events of the vector env's config, in time order."""
    cfg = env.unwrapped.config
    ev = [("start", 0.0)]  # the formation from the initial positions
    if cfg.loss_time is not None:
        ev.append(("loss", cfg.loss_time))
    if cfg.return_time is not None:
        ev.append(("return", cfg.return_time))
    ev += [(f"push {k + 1}", t) for k, (t, _) in enumerate(cfg.pushes)]
    return sorted(ev, key=lambda e: e[1])


def run(window_task, seeds, seed0=0, variant="thesis", duration=None, **kwargs):
    """Side errors (T, B) m, new contacts (T, B), times (T,) s and the events of one batched run."""
    if duration is not None:
        kwargs["duration"] = duration
    env = gym.make_vec("nsb_gym/Escort-v0", num_envs=seeds, vectorization_mode="vector_entry_point",
                       variant=variant, window_task=window_task, **kwargs)
    env.reset(seed=seed0)
    u = env.unwrapped
    sides, contacts, times = [], [], []
    done = np.zeros(seeds, dtype=bool)
    while not done.all():
        _, _, term, trunc, info = env.step(u.expert_action())
        sides.append(info["task_errors"]["sides"])
        contacts.append(info["new_contacts"])
        times.append(float(info["sim_time"][0]))
        done |= term | trunc
        if (term | trunc).any():  # the next step would reset those envs: stop at the first end
            break
    ev = events_of(u)
    env.close()
    return np.array(sides), np.array(contacts), np.array(times), ev


def table(window_task, sides, contacts, times, events, tol, within):
    """Rows (one per event) of the summary of one run."""
    rows = []
    for i, (name, t0) in enumerate(events):
        t1 = events[i + 1][1] if i + 1 < len(events) else np.inf
        w = (times >= t0) & (times < t1)
        s, tt = sides[w], times[w]
        bad = s >= tol  # (T_w, B)
        # settled at the step after the last one out of tolerance (if any step is within it)
        any_bad = bad.any(axis=0)
        last_bad = np.where(any_bad, bad.shape[0] - 1 - np.argmax(bad[::-1], axis=0), -1)
        settled = last_bad < bad.shape[0] - 1
        t_set = np.where(settled, tt[np.minimum(last_bad + 1, bad.shape[0] - 1)] - t0, np.nan)
        ok = settled & (t_set <= within)
        peak = s.max(axis=0)
        ts = t_set[settled]
        rows.append((window_task, name, t0, min(t1, times[-1]) - t0, peak.mean(), peak.max(),
                     np.median(ts) if ts.size else np.nan, ts.max() if ts.size else np.nan,
                     int(ok.sum()), sides.shape[1], int(contacts[w].sum()),
                     s[-1].max()))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=48, help="envs in the batch, seeds seed0 + i")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--window-task", nargs="+", default=["perimeter", "sides"],
                    choices=["perimeter", "sides"])
    ap.add_argument("--variant", default="thesis")
    ap.add_argument("--duration", type=float, default=None, help="s (default: the config's)")
    ap.add_argument("--tol", type=float, default=0.02, help="m, side tolerance")
    ap.add_argument("--within", type=float, default=10.0, help="s, the goal after each event")
    args = ap.parse_args(argv)
    print(f"# Escort-v0 variant={args.variant} seeds {args.seed0}..{args.seed0 + args.seeds - 1} "
          f"(B = {args.seeds}), NSB expert; tol {args.tol} m, goal within {args.within} s")
    print("# peak: max over the window of max_i |s_i - l| (mean / worst over seeds); settle: time "
          "from the event until every side stays within tol up to the next event (median / worst "
          "of the seeds that settle); ok: seeds settled within the goal; end: worst side error at "
          "the window's end")
    head = (f"{'task':<10}{'event':<8}{'t0 s':>6}{'win s':>7}{'peak mean':>10}{'peak max':>9}"
            f"{'settle med':>11}{'settle max':>11}{'ok':>8}{'contacts':>9}{'end max':>8}")
    rows = []
    for wt in args.window_task:
        t = time.perf_counter()
        out = run(wt, args.seeds, args.seed0, args.variant, args.duration)
        rows += table(wt, *out, args.tol, args.within)
        print(f"# {wt}: {time.perf_counter() - t:.1f} s wall", flush=True)
    print(head)
    for (wt, name, t0, win, pm, px, sm, sx, ok, n, c, end) in rows:
        print(f"{wt:<10}{name:<8}{t0:>6.1f}{win:>7.1f}{pm:>10.3f}{px:>9.3f}{sm:>11.2f}{sx:>11.2f}"
              f"{f'{ok}/{n}':>8}{c:>9d}{end:>8.3f}")


if __name__ == "__main__":
    main()
