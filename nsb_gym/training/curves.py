"""Learning curves with the NSB reference (issue 14): ``curve.png`` and ``curve.csv`` of a run.

The curve is the return of the training episodes (``monitor.csv``: the exploring policy, one row
per episode of an entry, so a shared-policy run logs each env's team return once per robot)
against the agent steps, as the median and interquartile band over bins of steps. The reference
lines are the NSB expert (the zero residual) on seeds 0..15 of the same mission, and with
``ideal`` NSB on the ideal variant, so the gap the residual is meant to close is on the figure:
each the median return over those seeds, with its interquartile band. Evaluations during training
(``eval/evaluations.npz``) are drawn as their median over the episodes with IQR bars.
"""

from __future__ import annotations

import csv
import os

import numpy as np

__all__ = ["learning_curve", "curve_figure", "read_monitor"]


def read_monitor(path):
    """(returns, lengths) of the episodes in an SB3 ``monitor.csv``."""
    with open(path) as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    return (np.array([float(r["r"]) for r in rows]), np.array([int(r["l"]) for r in rows]))


def _nsb_returns(spec, variant=None, seeds=16, progress=None):
    """NSB's episode returns (seeds,) on seeds 0 .. seeds - 1 of ``spec``'s mission."""
    from .batch_eval import run_batch

    kw = dict(spec.get("env_kwargs", {}))
    if variant is not None:
        kw["variant"] = variant
    eps = run_batch("nsb", dict(spec, env_kwargs=kw, residual=None), list(range(seeds)),
                    progress=progress)
    return np.array([np.sum(e.rewards) for e in eps], float)


def curve_figure(table, spec, references, ideal=None, evaluations=None):
    """The learning-curve figure (a matplotlib ``Figure``).

    Args:
        table: rows (agent steps, q25, median, q75, episodes) of the training returns' bins.
        spec: the run spec (``env``, ``env_kwargs``, ``algo``, ``multiagent``).
        references: name -> the NSB returns over the reference seeds: ``"nsb"`` (the zero
            residual) and, with ``ideal``, ``"nsb_<ideal>"``; each drawn as its median line and
            interquartile band.
        evaluations: (timesteps (k,), returns (k, episodes)) of the evaluations during training.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(table, float).reshape(-1, 5)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.fill_between(t[:, 0], t[:, 1], t[:, 3], alpha=0.25, color="C0",
                    label="training episodes, IQR")
    ax.plot(t[:, 0], t[:, 2], color="C0", label="training episodes, median")
    if evaluations is not None and len(evaluations[0]):
        steps, r = (np.asarray(a, float) for a in evaluations)
        r = r.reshape(len(steps), -1)
        q25, med, q75 = np.percentile(r, [25, 50, 75], axis=1)
        ax.errorbar(steps, med, yerr=[med - q25, q75 - med], fmt="s-", color="C2", ms=3,
                    capsize=2, lw=1, label=f"evaluation (deterministic, {r.shape[1]} episodes): "
                                           "median, IQR bars")
    looks = {"nsb": ("k", "--", "NSB expert = zero residual")}
    if ideal is not None:
        looks[f"nsb_{ideal}"] = ("C3", ":", f"NSB on the ideal variant ({ideal})")
    for k, v in references.items():
        c, ls, text = looks.get(k, ("C4", "-.", k))
        q25, med, q75 = np.percentile(np.asarray(v, float), [25, 50, 75])
        ax.axhspan(q25, q75, color=c, alpha=0.08, lw=0)
        ax.axhline(med, color=c, ls=ls, lw=1.4,
                   label=f"{text}: median, IQR band (seeds 0-{len(v) - 1})")
    from .common import variant_of

    variant = variant_of(spec)
    ax.set_title(f"{spec['env']} ({variant}): {spec.get('algo', 'ppo')}, "
                 f"{'shared policy' if spec.get('multiagent') else 'centralized'}", fontsize=9)
    ax.set_xlabel("agent steps (count)" if spec.get("multiagent") else "env steps (count)")
    ax.set_ylabel("episode return (team reward summed, dimensionless)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def learning_curve(out, spec, ideal=None, n_robots=1, bins=40, progress=False) -> dict:
    """Write ``out/curve.png`` and ``out/curve.csv`` from ``out/monitor.csv``; returns the NSB
    references (median returns over seeds 0-15, and their interquartile ranges) and the last
    bin's median (a dict for ``summary.json``)."""
    ret, length = read_monitor(os.path.join(out, "monitor.csv"))
    refs = {"nsb": _nsb_returns(spec, progress="curve: NSB reference, seeds 0-15" if progress else None)}
    if ideal is not None:
        refs[f"nsb_{ideal}"] = _nsb_returns(
            spec, ideal, progress=f"curve: NSB on {ideal}, seeds 0-15" if progress else None)
    ref = {k: float(np.median(v)) for k, v in refs.items()}
    iqr = {k: [float(q) for q in np.percentile(v, [25, 75])] for k, v in refs.items()}
    res = {"reference": ref, "reference_iqr": iqr, "episodes": int(ret.size)}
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
        for k, v in refs.items():
            w.writerow([f"# {k} return (seeds 0-{v.size - 1}): q25, median, q75, episodes",
                        iqr[k][0], ref[k], iqr[k][1], v.size])
    res["last_median"] = table[-1][2]
    ev = os.path.join(out, "eval", "evaluations.npz")
    evals = None
    if os.path.exists(ev):
        d = np.load(ev)
        evals = (d["timesteps"], d["results"])
    try:
        fig = curve_figure(table, spec, refs, ideal, evals)
        import matplotlib.pyplot as plt
    except ImportError:
        return res
    fig.savefig(os.path.join(out, "curve.png"), dpi=110)
    plt.close(fig)
    return res
