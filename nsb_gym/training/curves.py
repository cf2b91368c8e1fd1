"""Learning curves with the NSB reference (issue 14): ``curve.png`` and ``curve.csv`` of a run.

The curve is the return of the training episodes (``monitor.csv``: the exploring policy, one row
per episode of an entry, so a shared-policy run logs each env's team return once per robot)
against the agent steps, as the median and interquartile band over bins of steps. The reference
lines are the NSB expert (the zero residual) on seeds 0..15 of the same mission, and with
``ideal`` NSB on the ideal variant, so the gap the residual is meant to close is on the figure.
"""

from __future__ import annotations

import csv
import os

import numpy as np

__all__ = ["learning_curve", "read_monitor"]


def read_monitor(path):
    """(returns, lengths) of the episodes in an SB3 ``monitor.csv``."""
    with open(path) as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return (np.array([float(r["r"]) for r in rows]), np.array([int(r["l"]) for r in rows]))


def _nsb_return(spec, variant=None, seeds=16):
    from .batch_eval import run_batch

    kw = dict(spec.get("env_kwargs", {}))
    if variant is not None:
        kw["variant"] = variant
    eps = run_batch("nsb", dict(spec, env_kwargs=kw, residual=None), list(range(seeds)))
    return float(np.mean([np.sum(e.rewards) for e in eps]))


def learning_curve(out, spec, ideal=None, n_robots=1, bins=40, progress=False) -> dict:
    """Write ``out/curve.png`` and ``out/curve.csv`` from ``out/monitor.csv``; returns the NSB
    references and the last bin's median (a dict for ``summary.json``)."""
    ret, length = read_monitor(os.path.join(out, "monitor.csv"))
    if progress:
        print("learning curve: NSB reference on seeds 0-15 ...", flush=True)
    ref = {"nsb": _nsb_return(spec)}
    if ideal is not None:
        ref[f"nsb_{ideal}"] = _nsb_return(spec, ideal)
    res = {"reference": ref, "episodes": int(ret.size)}
    if ret.size == 0:
        return res
    steps = np.cumsum(length)
    edges = np.linspace(0, steps[-1], min(bins, ret.size) + 1)
    idx = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, len(edges) - 2)
    table = []
    for b in range(len(edges) - 1):
        r = ret[idx == b]
        if r.size:
            table.append((float(edges[b + 1]), *np.percentile(r, [25, 50, 75]), int(r.size)))
    with open(os.path.join(out, "curve.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["agent_steps", "q25", "median", "q75", "episodes"])
        w.writerows(table)
        for k, v in ref.items():
            w.writerow([f"# {k} return (seeds 0-15)", v, "", "", ""])
    res["last_median"] = table[-1][2]
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return res
    t = np.array(table)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.fill_between(t[:, 0], t[:, 1], t[:, 3], alpha=0.25, color="C0", label="training episodes, IQR")
    ax.plot(t[:, 0], t[:, 2], color="C0", label="training episodes, median")
    ev = os.path.join(out, "eval", "evaluations.npz")
    if os.path.exists(ev):
        d = np.load(ev)
        ax.plot(d["timesteps"], d["results"].mean(axis=1), "o-", color="C2", ms=3,
                label="evaluation (deterministic)")
    ax.axhline(ref["nsb"], color="k", ls="--", label="NSB expert (zero residual)")
    if ideal is not None:
        ax.axhline(ref[f"nsb_{ideal}"], color="C3", ls=":", label=f"NSB on the ideal variant ({ideal})")
    variant = spec.get("env_kwargs", {}).get("variant", "default")
    ax.set_title(f"{spec['env']} ({variant}): {spec.get('algo', 'ppo')}, "
                 f"{'shared policy' if spec.get('multiagent') else 'centralized'}", fontsize=9)
    ax.set_xlabel("agent steps" if spec.get("multiagent") else "env steps")
    ax.set_ylabel("episode return (team reward)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "curve.png"), dpi=110)
    plt.close(fig)
    return res
