"""Baselines, the numbers to beat (issue 25): the three expert methods on every mission and
variant, and the committed learned models, over one fixed set of seeds.

For every mission (its newest revision, the id the README gives) and variant, each expert method
(``nsb``, ``layered``, ``motor_schema``: :func:`nsb_gym.controllers.combine`'s compositions of
the mission's task stack) runs one episode in each of ``--seeds`` envs of one batched env, seeds
``seed0 .. seed0 + seeds - 1`` (``benchmarks/expert_rates.py``'s :func:`~expert_rates.rates`).
The vessel fleet's expert (``VesselFleet-v1``) is a reference fleet moved by the NSB and tracked by
line of sight: its ``layered`` and ``motor_schema`` rows move the reference fleet with that
composition instead (``reference_method=``), the vessels still tracking it by line of sight.

Every committed learned model (``results/*/model.zip`` with its ``config.json``) runs on the env
it was trained on (its config's id and ``env_kwargs``) over the same seeds, through the
evaluation's batched episodes (:mod:`nsb_gym.training.evaluate`); the three experts run on that
env too, so the model's rows stand beside the experts' of the same mission, variant and config.

Columns: success k/n (``info["success"]`` at the episode's end), median time to success (the
sim time from which the success flag held to the end, over the successful seeds), seeds with
contacts (any robot-robot, -obstacle, -ball or -wall contact; kick-to-goal's robot-ball contacts
are the kick and are not counted) and each of the mission's task errors (``info["task_errors"]``,
but the obstacle violation) at the episode's end, median over the seeds.

    python benchmarks/baselines.py [--missions rigid_formation,escort] [--seeds 32] [--seed0 1000]
        [--out docs/baselines_table.md] [--no-models]
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, ".."))
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

import expert_rates  # noqa: E402

from nsb_gym.envs.registry import MISSIONS, REVISIONS, load_latest, resolve  # noqa: E402
from nsb_gym.training.evaluate import EXPERTS, task_error_unit  # noqa: E402

METHODS = EXPERTS  # ("nsb", "layered", "motor_schema")
DEFAULT_OUT = os.path.join(ROOT, "docs", "baselines_table.md")


def latest_id(mission: str) -> str:
    """The Gymnasium id of the mission's newest revision (``nsb_gym/RigidFormation-v1``)."""
    name = load_latest(mission).__name__.rsplit(".", 1)[1]
    return next((i for i, m in REVISIONS.items() if m == name), MISSIONS[mission])


def method_kwargs(mission: str, method: str) -> dict:
    """Env kwargs a method needs: the vessel fleet's reference fleet moves with ``method``."""
    return {"reference_method": method} if mission == "vessel_fleet" else {}


def method_label(mission: str, method: str) -> str:
    """The method's name in the table (the vessel fleet's non-NSB rows say what they move)."""
    if mission == "vessel_fleet" and method != "nsb":
        return f"{method} (reference fleet)"
    return method


def from_episodes(eps) -> dict:
    """:func:`expert_rates.rates`'s dict from the evaluation's episodes (one per seed, the
    :class:`nsb_gym.training.evaluate.Episode` records): success at the last step, the time
    from which it held to the end, the episode's contacts and the last step's task errors."""
    n = len(eps)
    success = np.array([bool(e.success[-1]) for e in eps])
    since = np.full(n, np.nan)
    for b, e in enumerate(eps):
        if not success[b]:
            continue
        i = len(e.success) - 1
        while i > 0 and e.success[i - 1]:
            i -= 1
        since[b] = e.times[i]
    errors = {k: np.array([e.errors[-1][k] for e in eps], float) for k in eps[0].errors[-1]}
    return dict(success=success, time=since, contacts=np.array([e.collisions for e in eps]),
                errors=errors)


def row(method: str, r: dict) -> dict:
    """One table row from a rates dict: counts, the median time and the median final errors."""
    ok = np.asarray(r["success"], bool)
    t = np.asarray(r["time"], float)
    return {"method": method, "n": int(ok.size), "success": int(ok.sum()),
            "time": float(np.nanmedian(t)) if ok.any() else float("nan"),
            "contacts": int((np.asarray(r["contacts"]) > 0).sum()),
            "errors": {k: float(np.median(v)) for k, v in r["errors"].items() if k != "obstacle"}}


def expert_rows(mission, variant, seeds, seed0=1000, module=None, extra=None, methods=METHODS):
    """The rows of the expert methods on ``mission``'s ``variant`` (default: its newest
    revision, no kwargs over its defaults; ``module``/``extra``: another env and its kwargs).
    A method the env refuses gives a row with ``refused`` (the reason) and no numbers."""
    out = []
    for m in methods:
        kw = dict(extra or {}, **method_kwargs(mission, m))
        try:
            r = expert_rates.rates(mission, variant, "latest", seeds, seed0, extra=kw, method=m,
                                   module=module or load_latest(mission))
        except ValueError as e:
            out.append({"method": method_label(mission, m), "refused": str(e)})
            continue
        out.append(row(method_label(mission, m), r))
    return out


def committed_models(root=ROOT) -> list:
    """``results/*/model.zip`` with a ``config.json`` beside it, sorted."""
    paths = sorted(glob.glob(os.path.join(root, "results", "*", "model.zip")))
    return [p for p in paths if os.path.exists(os.path.join(os.path.dirname(p), "config.json"))]


def model_groups(paths) -> list:
    """The models grouped by the env they were trained on: [(env id, env_kwargs, [paths])]."""
    groups: dict = {}
    for p in paths:
        with open(os.path.join(os.path.dirname(p), "config.json")) as f:
            spec = json.load(f)
        key = (spec["env"], json.dumps(spec["env_kwargs"], sort_keys=True))
        groups.setdefault(key, []).append(p)
    return [(env, json.loads(kw), ps) for (env, kw), ps in groups.items()]


def model_rows(env_id, env_kwargs, paths, seeds, seed0=1000, root=ROOT):
    """The experts' rows on a models' env, then one row per model (the evaluation's batched
    episodes of its deterministic policy)."""
    import torch

    from nsb_gym.training.evaluate import _episodes, _ModelPolicy

    torch.set_num_threads(1)
    mission, module = resolve(env_id)
    kw = dict(env_kwargs)
    variant = kw.pop("variant")
    out = expert_rows(mission, variant, seeds, seed0, module=module, extra=kw)
    spec = {"env": env_id, "env_kwargs": env_kwargs, "residual": None}
    for p in paths:
        pol = _ModelPolicy(p)
        spec["residual"] = pol.spec.get("residual")
        eps = _episodes(pol.label, spec, list(range(seed0, seed0 + seeds)), pol, True)
        rel = os.path.relpath(os.path.dirname(p), root)
        out.append(row(f"{pol.label} (`{rel}`)", from_episodes(eps)))
    return out


# ---------------------------------------------------------------------- the table
def _num(x, digits=3):
    return "-" if not np.isfinite(x) else f"{x:.{digits}g}"


def _seconds(x):
    return "-" if not np.isfinite(x) else f"{x:.1f}"


def table(rows_by_variant, first_col="variant") -> str:
    """A Markdown table of ``[(variant, rows)]``; one column per task error of the rows."""
    keys = list(dict.fromkeys(k for _, rows in rows_by_variant for r in rows
                              for k in r.get("errors", {})))
    head = ([first_col, "method", "success", "median time to success (s)", "seeds with contacts"]
            + [f"final {k} ({task_error_unit(k)})" for k in keys])
    lines = ["| " + " | ".join(head) + " |",
             "|---|---|" + "---:|" * (len(head) - 2)]
    for v, rows in rows_by_variant:
        for r in rows:
            if "refused" in r:
                cells = [v, r["method"], "not run: " + r["refused"].replace("|", "/")]
                cells += [""] * (len(head) - len(cells))
            else:
                cells = [v, r["method"], f"{r['success']}/{r['n']}", _seconds(r["time"]),
                         str(r["contacts"])] + [_num(r["errors"][k]) if k in r["errors"] else ""
                                                for k in keys]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def generate(missions, seeds=32, seed0=1000, models=True, progress=True, root=ROOT) -> str:
    """The page's Markdown: one table per mission (its newest id), then one per models' env."""
    from tqdm import tqdm

    jobs = [(m, v) for m in missions for v in expert_rates.variants(m)]
    groups = model_groups(committed_models(root)) if models else []
    groups = [g for g in groups if resolve(g[0])[0] in missions]
    bar = tqdm(total=len(jobs) + len(groups), desc="baselines", unit="variant",
               disable=not progress, file=sys.stderr)
    parts = [f"<!-- generated by benchmarks/baselines.py --seeds {seeds} --seed0 {seed0}; "
             "do not edit -->", ""]
    t0 = time.perf_counter()
    for mission in missions:
        per = []
        for v in expert_rates.variants(mission):
            bar.set_postfix_str(f"{mission}/{v}")
            per.append((f"`{v}`", expert_rows(mission, v, seeds, seed0)))
            bar.update(1)
        parts += [f"### {mission}: `{latest_id(mission)}`", "", table(per)]
    if groups:
        parts += ["### Learned models", "",
                  "Each committed model on the env it was trained on, beside the three experts "
                  "on that env, same seeds.", ""]
    for env_id, kw, paths in groups:
        bar.set_postfix_str(env_id)
        rows = model_rows(env_id, kw, paths, seeds, seed0, root)
        bar.update(1)
        kws = ", ".join(f"{k}={v!r}" for k, v in kw.items() if k != "variant")
        parts += [f"#### `{env_id}`, variant `{kw.get('variant')}`" + (f", {kws}" if kws else ""),
                  "", table([(f"`{kw.get('variant')}`", rows)])]
    bar.close()
    if progress:
        print(f"baselines: {time.perf_counter() - t0:.0f} s wall", file=sys.stderr)
    return "\n".join(parts)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", default=",".join(MISSIONS),
                    help="comma separated (default: every mission)")
    ap.add_argument("--seeds", type=int, default=32, help="episodes per row (one per seed)")
    ap.add_argument("--seed0", type=int, default=1000,
                    help="the first seed (1000 on: seeds the tests do not use)")
    ap.add_argument("--out", default=DEFAULT_OUT, help="the Markdown file written ('' : none)")
    ap.add_argument("--no-models", action="store_true", help="leave the learned models out")
    args = ap.parse_args(argv)
    missions = args.missions.split(",")
    for m in missions:
        if m not in MISSIONS:
            ap.error(f"unknown mission {m!r}; expected one of {sorted(MISSIONS)}")
    if args.seeds < 1:
        ap.error("--seeds: expected >= 1")
    text = generate(missions, args.seeds, args.seed0, models=not args.no_models)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
