#!/usr/bin/env python
"""The README's compact table from an evaluation's ``results.csv`` (``train/evaluate.py --out DIR``).

    python train/summarize.py results/rigid_drift/results.csv [--primary barycenter] [--extra formation]

Columns: return, the paired difference to NSB and the share of the NSB gap recovered (both with
their 95 % intervals), the primary task error and its paired difference, any ``--extra`` task
errors, contacts per episode and the success rate.
"""

from __future__ import annotations

import argparse
import csv
import math


def _f(x, d=3):
    x = float(x)
    return "n/a" if math.isnan(x) else f"{x:.{d}g}"


def _pm(m, h, d=3):
    m, h = float(m), float(h)
    if math.isnan(m):
        return "n/a"
    return f"{m:.{d}g}" if math.isnan(h) or h == 0 else f"{m:.{d}g} ± {h:.2g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("--primary", default="barycenter")
    ap.add_argument("--extra", default="formation", help="comma-separated task errors to add")
    args = ap.parse_args(argv)
    rows = list(csv.DictReader(open(args.csv)))
    p, extra = args.primary, [e for e in args.extra.split(",") if e]
    gap = "gap_recovered_mean" in rows[0]
    head = ["method", "return", "Δ return vs NSB"] + (["gap recovered"] if gap else []) + \
        [f"{p} (m)", f"Δ {p} vs NSB (m)"] + [f"{e} (m)" for e in extra] + ["contacts", "success"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        cells = [r["method"], _pm(r["return_mean"], r["return_ci95"], 4),
                 _pm(r["return_vs_nsb_mean"], r["return_vs_nsb_ci95"])]
        if gap:
            g, h = float(r["gap_recovered_mean"]), float(r["gap_recovered_ci95"])
            cells.append("n/a" if math.isnan(g) else f"{g:.0%} ± {h:.0%}")
        cells += [_f(r[f"final_{p}_mean"]),
                  _pm(r[f"final_{p}_vs_nsb_mean"], r[f"final_{p}_vs_nsb_ci95"], 2)]
        cells += [_f(r[f"final_{e}_mean"]) for e in extra]
        cells += [_pm(r["collisions_mean"], r["collisions_ci95"], 2),
                  f"{float(r['success_rate']):.0%}"]
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
