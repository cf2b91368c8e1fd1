"""Expert-vs-learned evaluation on the same seeds: NSB, layered, motor schema, zero residual and
trained PPO runs (residual null-projected or not, from scratch).

``python train/evaluate.py --env ID --model DIR/model.zip [--model ...] --episodes N --out DIR``
(or ``nsb-gym evaluate ...``) writes to ``--out``::

    results.md    the table (mean and 95 % interval over episodes)   results.csv  the same, CSV
    episodes.csv  one row per method and episode                     figure.png   matplotlib summary
                  (:func:`evaluation_figure`)
    side_by_side.gif  NSB (left) vs the first model (right) on the first seed

Metrics per episode:

* ``return``: the sum of the mission's rewards;
* ``final_<task>``: each task error (priority order, the mission's ``info["task_errors"]``),
  averaged over the last ``final_window`` seconds (default 5 s) so that measurement noise does not
  decide the number;
* ``collisions``: contacts over the episode; ``min_separation``: the smallest surface gap (m);
* ``time_to_success``: the first time (s) from which the mission's success flag holds for
  ``hold`` seconds (default 1 s) in a row, NaN if never; ``success``: whether that happened.

The 95 % interval is the Student t half-width ``t(0.975, N-1) s / sqrt(N)``; time to success is
averaged over the successful episodes only (their count is the success rate). When NSB is among
the methods, the table adds the *paired* differences to NSB on the same seeds (return, and time to
success over the seeds where both succeed), with their 95 % intervals.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._help import HelpFormatter
from ..envs.core.scenario import TASK_UNITS, task_error_unit  # noqa: F401  (re-exported here)

__all__ = ["build_parser", "evaluate", "main", "run_episode", "mean_ci95", "EXPERTS",
           "evaluation_figure", "figure_title", "seed_text", "task_error_unit"]

EXPERTS = ("nsb", "layered", "motor_schema")


@dataclass
class Episode:
    """Per-step record of one episode."""

    method: str
    seed: int
    times: list = field(default_factory=list)
    rewards: list = field(default_factory=list)
    errors: list = field(default_factory=list)  # list of dicts
    success: list = field(default_factory=list)
    min_sep: list = field(default_factory=list)
    collisions: int = 0
    frames: list = field(default_factory=list)

    def metrics(self, final_window=5.0, hold=1.0) -> dict:
        t = np.asarray(self.times)
        names = list(self.errors[0]) if self.errors else []
        last = t >= (t[-1] - final_window + 1e-9) if t.size else np.zeros(0, bool)
        out = {"method": self.method, "seed": self.seed, "return": float(np.sum(self.rewards))}
        for k in names:
            out[f"final_{k}"] = float(np.mean([e[k] for e, keep in zip(self.errors, last) if keep]))
        out["collisions"] = int(self.collisions)
        out["min_separation"] = float(np.min(self.min_sep)) if self.min_sep else float("nan")
        dt = float(t[1] - t[0]) if t.size > 1 else 0.1
        need = max(1, int(round(hold / dt)))
        run, tts = 0, float("nan")
        for i, ok in enumerate(self.success):
            run = run + 1 if ok else 0
            if run >= need:
                tts = float(t[i - need + 1])
                break
        out["time_to_success"] = tts
        out["success"] = bool(np.isfinite(tts))
        return out


# ---------------------------------------------------------------------- policies
class _ModelPolicy:
    """A saved PPO run: model, its run spec and (optionally) its normalization statistics."""

    def __init__(self, model_path):
        from stable_baselines3 import PPO, SAC

        from .common import label_of, load_spec

        self.spec = load_spec(model_path)
        self.label = label_of(self.spec)
        algo = SAC if self.spec.get("algo") == "sac" else PPO
        self.model = algo.load(model_path, device="cpu")
        self.obs_rms = None
        vn = os.path.join(os.path.dirname(os.path.abspath(model_path)), "vecnormalize.pkl")
        name = os.path.basename(model_path)
        if name.startswith("model_") and name.endswith("_steps.zip"):  # a checkpoint
            vn = os.path.join(os.path.dirname(os.path.abspath(model_path)),
                              name.replace("model_", "model_vecnormalize_").replace(".zip", ".pkl"))
            if not os.path.exists(vn):
                raise FileNotFoundError(f"{vn}: the checkpoint's normalization statistics are "
                                        "missing (checkpoints before save_vecnormalize)")
        if os.path.exists(vn):
            import pickle

            with open(vn, "rb") as f:
                stats = pickle.load(f)
            self.obs_rms, self.clip_obs, self.eps = stats.obs_rms, stats.clip_obs, stats.epsilon

    def act(self, obs):
        obs = np.asarray(obs, np.float32)
        if self.obs_rms is not None:
            obs = np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.eps),
                          -self.clip_obs, self.clip_obs).astype(np.float32)
        a, _ = self.model.predict(obs, deterministic=True)
        return a


def run_episode(method, spec, seed, policy=None, render=False, record_every=2, max_frames=400,
                progress=None):
    """Run one episode of ``method`` (an expert name, ``zero_residual`` or a model's label with
    ``policy``) on the env described by ``spec``; returns an :class:`Episode`. ``progress``: a
    description to show a progress bar over the episode's steps, or None."""
    from .common import make_gym_env, make_parallel_env

    ep = Episode(method, seed)
    mode = "rgb_array" if render else None
    multi = policy is not None and policy.spec.get("multiagent")
    if multi:
        env = make_parallel_env(dict(policy.spec, env_kwargs=spec["env_kwargs"]), render_mode=mode)
        obs, infos = env.reset(seed=seed)
        agents = list(env.possible_agents)
    else:
        if method in EXPERTS:
            s = dict(spec, residual=None)
        elif method == "zero_residual":
            s = dict(spec, residual=spec.get("residual") or {})
        else:
            s = dict(policy.spec, env_kwargs=spec["env_kwargs"])
        env = make_gym_env(s, render_mode=mode)
        obs, info = env.reset(seed=seed)
    from ..media import progress_bar

    bar = progress_bar(env.unwrapped.config.max_steps, progress, leave=False)
    step = 0
    while True:
        if render and step % record_every == 0 and len(ep.frames) < max_frames:
            ep.frames.append(env.render())
        if multi:
            acts = policy.act(np.stack([obs[a] for a in agents]))
            obs, rew, terms, truncs, infos = env.step({a: acts[i] for i, a in enumerate(agents)
                                                       if a in env.agents})
            info, r = infos[agents[0]], rew[agents[0]]
            done = not env.agents
        else:
            if method in EXPERTS:
                a = env.unwrapped.expert_action(method)
            elif method == "zero_residual":
                a = np.zeros(env.action_space.shape, np.float32)
            else:
                a = policy.act(obs)
            obs, r, term, trunc, info = env.step(a)
            done = term or trunc
        ep.times.append(float(info["sim_time"]))
        ep.rewards.append(float(r))
        ep.errors.append(dict(info["task_errors"]))
        ep.success.append(bool(info["success"]))
        ep.min_sep.append(float(info["min_separation"]))
        ep.collisions = int(info["collisions"])
        step += 1
        bar.update(1)
        if done:
            break
    bar.close()
    env.close()
    return ep


# ---------------------------------------------------------------------- aggregation
def mean_ci95(x):
    """Mean, Student t 95 % half-width and count of the finite values of ``x`` (NaN half-width
    for fewer than two values)."""
    from scipy import stats

    x = np.asarray([v for v in x if np.isfinite(v)], float)
    if x.size == 0:
        return float("nan"), float("nan"), 0
    if x.size == 1:
        return float(x[0]), float("nan"), 1
    half = stats.t.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
    return float(x.mean()), float(half), int(x.size)


def aggregate(rows) -> list:
    """One summary dict per method: ``<metric>_mean``, ``<metric>_ci95``, success rate.

    With an ``nsb`` method: the paired differences to it on the same seeds (``<metric>_vs_nsb``
    for the return, time to success and every final task error). With an ``nsb_ideal`` method
    too (NSB on the ideal variant, :func:`evaluate`'s ``ideal``): ``gap_recovered``, the share of
    the NSB return gap (ideal minus disturbed) that the method's paired return difference
    recovers, with the same relative interval."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    keys = [k for k in rows[0] if k not in ("method", "seed", "success")]
    ref = {r["seed"]: r for r in rows if r["method"] == "nsb"}
    ideal = {r["seed"]: r for r in rows if r["method"] == "nsb_ideal"}
    gap = float("nan")
    if ref and ideal:
        gap = float(np.mean([ideal[s]["return"] - ref[s]["return"] for s in ideal if s in ref]))
    out = []
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        d = {"method": m, "episodes": len(rs), "success_rate": float(np.mean([r["success"] for r in rs]))}
        for k in keys:
            mean, half, cnt = mean_ci95([r[k] for r in rs])
            d[f"{k}_mean"], d[f"{k}_ci95"] = mean, half
            if k == "time_to_success":
                d["n_success"] = cnt
        if ref:
            # paired differences against NSB on the same seeds (return: higher is better)
            for k in ["return", "time_to_success"] + [k for k in keys if k.startswith("final_")]:
                diff = [r[k] - ref[r["seed"]][k] for r in rs if r["seed"] in ref]
                d[f"{k}_vs_nsb_mean"], d[f"{k}_vs_nsb_ci95"], _ = mean_ci95(diff)
            if np.isfinite(gap) and gap != 0:
                d["gap_recovered_mean"] = d["return_vs_nsb_mean"] / gap
                d["gap_recovered_ci95"] = d["return_vs_nsb_ci95"] / abs(gap)
        out.append(d)
    return out


def _fmt(mean, half, digits=3):
    if not np.isfinite(mean):
        return "n/a"
    if not np.isfinite(half):
        return f"{mean:.{digits}g}"
    return f"{mean:.{digits}g} ± {half:.2g}"


def markdown_table(summary, title="", primary=None) -> str:
    """The summary as a markdown table (mean ± 95 % half-width); with NSB among the methods,
    the paired differences to it (return, the ``primary`` task error: default the first task that
    is not obstacle avoidance, time to success) and, with ``nsb_ideal``, the gap recovered."""
    err_keys = [k[:-5] for k in summary[0] if k.startswith("final_") and k.endswith("_mean")
                and not k.endswith("_vs_nsb_mean")]
    paired = "return_vs_nsb_mean" in summary[0]
    if primary is None:
        primary = next((k for k in err_keys if k != "final_obstacle"), err_keys[0] if err_keys else None)
    elif not primary.startswith("final_"):
        primary = "final_" + primary
    if paired and primary is not None and f"{primary}_vs_nsb_mean" not in summary[0]:
        raise ValueError(f"primary: unknown task {primary[6:]!r}; expected one of "
                         f"{[k[6:] for k in err_keys]}")
    gap = "gap_recovered_mean" in summary[0]
    head = (["method", "return"] + (["Δ return vs nsb"] if paired else [])
            + (["gap recovered"] if gap else [])
            + [k.replace("final_", "") for k in err_keys]
            + ([f"Δ {primary[6:]} vs nsb"] if paired and primary else [])
            + ["collisions", "min sep (m)", "time to success (s)"]
            + (["Δ time vs nsb (s)"] if paired else []) + ["success"])
    lines = ([f"### {title}", ""] if title else []) + ["| " + " | ".join(head) + " |",
                                                        "|" + "---|" * len(head)]
    for d in summary:
        cells = [d["method"], _fmt(d["return_mean"], d["return_ci95"], 4)]
        if paired:
            cells.append(_fmt(d["return_vs_nsb_mean"], d["return_vs_nsb_ci95"]))
        if gap:
            g, h = d["gap_recovered_mean"], d["gap_recovered_ci95"]
            cells.append("n/a" if not np.isfinite(g) else f"{g:.0%} ± {h:.0%}" if np.isfinite(h)
                         else f"{g:.0%}")
        cells += [_fmt(d[f"{k}_mean"], d[f"{k}_ci95"]) for k in err_keys]
        if paired and primary:
            cells.append(_fmt(d[f"{primary}_vs_nsb_mean"], d[f"{primary}_vs_nsb_ci95"]))
        cells += [_fmt(d["collisions_mean"], d["collisions_ci95"]),
                  _fmt(d["min_separation_mean"], d["min_separation_ci95"]),
                  _fmt(d["time_to_success_mean"], d["time_to_success_ci95"])]
        if paired:
            cells.append(_fmt(d["time_to_success_vs_nsb_mean"], d["time_to_success_vs_nsb_ci95"]))
        cells.append(f"{d['success_rate']:.0%}")
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "a ± b: the mean over the episodes and the half-width of its 95 % confidence "
              "interval (Student's t); Δ vs nsb: paired differences on the same seeds."]
    return "\n".join(lines) + "\n"


def _write_csv(path, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


#: units of the task errors that are not in metres (the others are distances, m)


def seed_text(seeds) -> str:
    """Seeds as ranges: ``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    seeds = sorted(int(x) for x in seeds)
    runs: list[list[int]] = []  # [first, last] of each run of consecutive seeds
    for x in seeds:
        if runs and x == runs[-1][1] + 1:
            runs[-1][1] = x
        else:
            runs.append([x, x])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def figure_title(env_id, env_kwargs, seeds) -> str:
    """``"<mission> (<variant>), <N> episodes, seeds <A-B>"`` (the default variant named)."""
    from ..envs.registry import GYM_IDS, REVISIONS, resolve
    from .common import variant_of

    mission = GYM_IDS.get(env_id, env_id)
    variant = (env_kwargs or {}).get("variant")
    if env_id in GYM_IDS or env_id in REVISIONS:
        mission = resolve(env_id)[0]
        variant = variant_of({"env": env_id, "env_kwargs": env_kwargs})
    n = len(seeds)
    return (f"{mission} ({variant or 'default'}), {n} episode{'s' * (n != 1)}, "
            f"seed{'s' * (n != 1)} {seed_text(seeds)}")


def _styles(methods) -> dict:
    """One (colour, line style, marker, hatch) per method, the same in every panel: NSB solid
    black, the zero residual dashed orange with circles (it retraces NSB, so both show)."""
    fixed = {"nsb": ("k", "-", None, ""), "zero_residual": ("C1", "--", "o", "//"),
             "nsb_ideal": ("C3", ":", "^", "..")}
    free = iter([("C0", "-", None, ""), ("C2", "-.", "s", ""), ("C4", (0, (5, 1)), "D", ""),
                 ("C5", (0, (3, 1, 1, 1)), "v", ""), ("C6", "-", "x", ""), ("C7", "-.", "+", ""),
                 ("C8", "--", "*", ""), ("C9", ":", "p", "")] * 4)
    keys = ("color", "ls", "marker", "hatch")
    return {m: dict(zip(keys, fixed[m] if m in fixed else next(free))) for m in methods}


def evaluation_figure(episodes, summary, title="", primary=None):
    """The evaluation figure (a matplotlib ``Figure``): a) the return per episode as a box plot
    by method (median, IQR box, 1.5 IQR whiskers, mean as a diamond), b) the ``primary`` task
    error (default: the first task that is not obstacle avoidance) against time, median over the
    seeds with the interquartile band, c) the collisions per episode, mean with the Student t
    95 % interval over the seeds (the table's, clipped at 0). ``title`` is the figure's title
    (:func:`figure_title`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = [d["method"] for d in summary]
    names = list(episodes[0].errors[0])
    key = primary[6:] if primary and primary.startswith("final_") else primary
    if key is None:
        key = next((k for k in names if k != "obstacle"), names[0])
    st = _styles(methods)
    x = np.arange(len(methods))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    ax = axes[0]
    rets = [[float(np.sum(e.rewards)) for e in episodes if e.method == m] for m in methods]
    box = ax.boxplot(rets, positions=x, widths=0.6, patch_artist=True, showmeans=True,
                     meanprops=dict(marker="D", markerfacecolor="w", markeredgecolor="k", ms=4),
                     medianprops=dict(color="k"))
    for patch, m in zip(box["boxes"], methods, strict=True):
        patch.set(facecolor=st[m]["color"], alpha=0.45, hatch=st[m]["hatch"])
    ax.set_xticks(x, methods, rotation=30, ha="right")
    ax.set_xlabel("method")
    ax.set_ylabel("episode return (sum of rewards, dimensionless)")
    ax.set_title("a) return per episode (median, IQR, 1.5 IQR whiskers; diamond: mean)",
                 fontsize=9)
    ax = axes[1]
    unit = task_error_unit(key)
    positive = True
    for m in methods:
        eps = [e for e in episodes if e.method == m]
        k = min(len(e.times) for e in eps)
        v = np.array([[row[key] for row in e.errors[:k]] for e in eps])
        q25, med, q75 = np.percentile(v, [25, 50, 75], axis=0)
        t = np.asarray(eps[0].times[:k])
        s_ = st[m]
        ax.fill_between(t, q25, q75, color=s_["color"], alpha=0.15, lw=0)
        ax.plot(t, med, color=s_["color"], ls=s_["ls"], marker=s_["marker"], ms=4,
                markevery=max(1, k // 12), label=f"{m} (n = {len(eps)})")
        positive = positive and bool((q25 > 0).all())
    if positive:
        ax.set_yscale("log")
    else:
        ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(f"{key} error [{unit}]")
    ax.set_title(f"b) {key} error, median over seeds (band: IQR)", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[2]
    mean = np.array([d["collisions_mean"] for d in summary])
    half = np.array([d["collisions_ci95"] if np.isfinite(d["collisions_ci95"]) else 0.0
                     for d in summary])
    ax.bar(x, mean, yerr=[np.minimum(half, mean), half], capsize=4, alpha=0.6,
           color=[st[m]["color"] for m in methods], error_kw=dict(ecolor="k", lw=1))
    for patch, m in zip(ax.patches, methods, strict=True):
        patch.set_hatch(st[m]["hatch"])
    ax.set_xticks(x, methods, rotation=30, ha="right")
    ax.set_xlabel("method")
    ax.set_ylabel("collisions per episode [count]")
    ax.set_title("c) collisions, mean and Student t 95 % CI over seeds (clipped at 0)",
                 fontsize=9)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def _figure(path, episodes, summary, title="", primary=None):
    fig = evaluation_figure(episodes, summary, title, primary)
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)


def _titled(frame, title):
    """``frame`` (H, W, 3) with a 22-pixel title bar above it."""
    from PIL import Image, ImageDraw, ImageFont

    bar = Image.new("RGB", (frame.shape[1], 22), (255, 255, 255))
    try:
        font = ImageFont.load_default(size=15)
    except TypeError:  # Pillow < 10.1: the bitmap font
        font = ImageFont.load_default()
    ImageDraw.Draw(bar).text((6, 3), title, fill=(20, 20, 20), font=font)
    return np.concatenate([np.asarray(bar), frame], axis=0)


def _video(path, left, right, fps=5, titles=("NSB", "learned"), progress=False):
    """The side-by-side GIF: ``left`` and ``right`` films, each under its title, ``fps`` frames
    per second of the GIF."""
    from ..media import save_gif

    k = min(len(left.frames), len(right.frames))
    frames = [np.concatenate([_titled(a, titles[0]),
                              np.full((a.shape[0] + 22, 6, 3), 255, np.uint8),
                              _titled(b, titles[1])], axis=1)
              for a, b in zip(left.frames[:k], right.frames[:k])]
    save_gif(path, frames, 1000.0 / fps,
             desc=f"writing {os.path.basename(path)}" if progress else None)


# ---------------------------------------------------------------------- driver
def parse_seeds(text: str) -> list:
    """``"A-B"`` (inclusive) or ``"A"`` -> the list of seeds; a clear error otherwise."""
    parts = str(text).split("-")
    try:
        lo, hi = (int(parts[0]), int(parts[-1])) if len(parts) in (1, 2) else (None, None)
    except ValueError:
        lo = hi = None
    if lo is None or hi is None or hi < lo or lo < 0:
        raise ValueError(f"seeds: expected 'A-B' with 0 <= A <= B (or one seed 'A'), got {text!r}")
    return list(range(lo, hi + 1))


def _episodes(label, spec, seeds, policy, batched, method=None):
    """Episodes of one job on ``seeds``: batched (:func:`~.batch_eval.run_batch`, at most 64
    seeds per batch) or one env per seed (:func:`run_episode`)."""
    method = method or label
    from .batch_eval import run_batch

    eps = []
    if not batched:
        eps = [run_episode(method, spec, s, policy=policy) for s in seeds]
        seeds = []
    for i in range(0, len(seeds), 64):
        chunk = seeds[i:i + 64]
        runs = []
        # consecutive runs of seeds (run_batch seeds env b with first + b)
        for s in chunk:
            if runs and s == runs[-1][-1] + 1:
                runs[-1].append(s)
            else:
                runs.append([s])
        for r in runs:
            eps += run_batch(method, spec, r, policy=policy)
    for e in eps:
        e.method = label
    return eps


def evaluate(env_id=None, models=(), episodes=5, out="eval_out", seed=100_000, methods=None,
             env_kwargs=None, video=True, progress=True, final_window=5.0, hold=1.0, seeds=None,
             ideal=None, rules=(), primary=None, batched=True, residual=None) -> dict:
    """Evaluate the experts, the zero residual, scripted rules and every model on the same
    seeds; write the files.

    Args:
        env_id: the registered id (default: the first model's; must match the models' runs).
        models: paths of ``model.zip`` files from ``ppo_residual.py`` / ``sac_residual.py`` runs.
        episodes: seeds ``seed .. seed + episodes - 1`` (unless ``seeds`` is given).
        seeds: the seeds (a list, or ``"A-B"``), instead of ``seed`` and ``episodes``.
        methods: subset of the expert names and ``zero_residual`` (default: all).
        env_kwargs: mission kwargs (default: the first model's; e.g. ``{"variant": "hard"}``).
        ideal: a variant name: adds ``nsb_ideal``, NSB on that variant (the rest of
            ``env_kwargs`` kept), and the share of the NSB gap each method recovers.
        rules: scripted residual rules (:data:`~.rules.RULES` names) to add, each null-projected
            and unprojected.
        primary: the task error whose paired difference the table shows (default: the first
            task that is not obstacle avoidance).
        batched: run each method's seeds in one batched env (same numbers, much faster).
        residual: the residual wrapper kwargs of ``zero_residual`` and the rules (default: the
            first residual model's).
    """
    if isinstance(seeds, str):
        seeds = parse_seeds(seeds)
    if seeds is None:
        if episodes < 1:
            raise ValueError(f"episodes: expected >= 1, got {episodes}")
        seeds = [seed + i for i in range(episodes)]
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds: expected at least one seed")
    episodes = len(seeds)
    policies = [_ModelPolicy(m) for m in models]
    if env_id is None:
        if not policies:
            raise ValueError("env: give --env, or a --model whose config.json names it")
        env_id = policies[0].spec["env"]
    for p in policies:
        if p.spec["env"] != env_id:
            raise ValueError(f"--model was trained on {p.spec['env']}, not {env_id}")
    if env_kwargs is None:
        env_kwargs = dict(policies[0].spec["env_kwargs"]) if policies else {}
    if residual is None:
        residual = next((p.spec["residual"] for p in policies if p.spec.get("residual")), None)
    spec = {"env": env_id, "env_kwargs": env_kwargs, "residual": residual}
    base = list(methods) if methods else list(EXPERTS) + ["zero_residual"]
    for m in base:
        if m not in EXPERTS + ("zero_residual",):
            raise ValueError(f"methods: unknown {m!r}; expected {EXPERTS + ('zero_residual',)}")
    from .rules import make_rule

    rule_pols = [make_rule(r, env_id, env_kwargs, project, residual)
                 for r in rules for project in ("null", "none")]
    labels: list[str] = []
    seen: dict[str, int] = {}
    for p in policies:
        seen[p.label] = seen.get(p.label, 0) + 1
        labels.append(p.label if seen[p.label] == 1 else f"{p.label}_{seen[p.label]}")
    # (label, policy: None for an expert, else a model or a rule with act(obs), spec, method)
    jobs: list[tuple[str, Any, dict, str]] = [(m, None, spec, m) for m in base]
    if ideal is not None:
        jobs.append(("nsb_ideal", None, dict(spec, env_kwargs=dict(env_kwargs, variant=ideal)), "nsb"))
    jobs += [(r.label, r, spec, r.label) for r in rule_pols]
    jobs += [(lab, p, spec, lab) for lab, p in zip(labels, policies)]
    os.makedirs(out, exist_ok=True)
    from ..media import progress_bar

    bar = progress_bar(len(jobs), "evaluate" if progress else None, unit="method")
    eps, rows, film = [], [], {}
    for label, pol, sp, method in jobs:
        got = _episodes(label, sp, seeds, pol, batched, method)
        eps += got
        rows += [e.metrics(final_window, hold) for e in got]
        if video and (label == "nsb" or (pol is not None and labels and label == labels[0])):
            film[label] = run_episode(method, sp, seeds[0], policy=pol, render=True,
                                      progress=f"filming {label}" if progress else None)
        bar.update(1)
    bar.close()
    summary = aggregate(rows)
    n_ep = len(seeds)
    title = (f"{env_id} {json.dumps(env_kwargs)}: {n_ep} episode{'s' * (n_ep != 1)}, "
             f"seed{'s' * (n_ep != 1)} {seed_text(seeds)}")
    if ideal is not None:
        title += f" (ideal: variant {ideal!r})"
    table = markdown_table(summary, title, primary)
    with open(os.path.join(out, "results.md"), "w") as f:
        f.write(table)
    _write_csv(os.path.join(out, "results.csv"), summary)
    _write_csv(os.path.join(out, "episodes.csv"), rows)
    files = ["results.md", "results.csv", "episodes.csv"]
    try:
        _figure(os.path.join(out, "figure.png"), eps, summary,
                figure_title(env_id, env_kwargs, seeds), primary)
        files.append("figure.png")
    except ImportError:
        pass
    if video and "nsb" in film and labels and labels[0] in film:
        _video(os.path.join(out, "side_by_side.gif"), film["nsb"], film[labels[0]],
               titles=("NSB expert", labels[0]), progress=progress)
        files.append("side_by_side.gif")
    return {"out": out, "files": files, "table": table, "summary": summary}


def build_parser(prog="evaluate.py") -> argparse.ArgumentParser:
    """Command-line options of the evaluator."""
    ap = argparse.ArgumentParser(prog=prog, description="Evaluate NSB, baselines and PPO runs on the same seeds",
                                 formatter_class=HelpFormatter)
    ap.add_argument("--env", default=None,
                    help="registered nsb_gym id (default: the first model's config.json)")
    ap.add_argument("--model", action="append", default=[], help="DIR/model.zip (repeatable)")
    ap.add_argument("--episodes", type=int, default=5, help="episodes per method (seeds --seed ...)")
    ap.add_argument("--out", default="eval_out", help="output folder (tables, figure, video)")
    ap.add_argument("--seed", type=int, default=100_000, help="first evaluation seed")
    ap.add_argument("--seeds", default=None,
                    help="seed range A-B (inclusive), instead of --seed and --episodes")
    ap.add_argument("--ideal", default=None,
                    help="ideal variant: adds NSB on it and the share of the NSB gap recovered")
    ap.add_argument("--rules", default="",
                    help="comma-separated scripted residual rules to add (counter_current)")
    ap.add_argument("--primary", default=None,
                    help="task error shown as a paired difference (default: first non-obstacle)")
    ap.add_argument("--residual", default=None,
                    help="JSON residual kwargs for zero_residual and the rules (default: the "
                         "first residual model's)")
    ap.add_argument("--batched", action=argparse.BooleanOptionalAction, default=True,
                    help="run each method's seeds in one batched env")
    ap.add_argument("--methods", default=None,
                    help="comma-separated subset of nsb,layered,motor_schema,zero_residual")
    ap.add_argument("--variant", default=None, help="mission variant (default: the first model's)")
    ap.add_argument("--env-kwargs", default=None, help="JSON mission kwargs (default: the first model's)")
    ap.add_argument("--video", action=argparse.BooleanOptionalAction, default=True,
                    help="write a GIF of the first episode per method")
    ap.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True,
                    help="progress bars")
    ap.add_argument("--torch-threads", type=int, default=1,
                    help="torch CPU threads (the models' small MLPs run fastest on one)")
    return ap


def main(argv=None, prog="evaluate.py") -> int:
    """Entry point of ``train/evaluate.py`` and ``nsb-gym evaluate``."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    args = build_parser(prog).parse_args(argv)
    kw = json.loads(args.env_kwargs) if args.env_kwargs else None
    if args.variant is not None:
        kw = dict(kw or {}, variant=args.variant)
    methods = args.methods.split(",") if args.methods else None
    if args.model:  # models: torch's threads (one by default, as training)
        try:
            from ..wrappers.sb3 import set_torch_threads
        except ImportError:  # no train extra: the models' loading says so
            pass
        else:
            set_torch_threads(args.torch_threads)
    try:
        res = evaluate(args.env, args.model, args.episodes, args.out, args.seed, methods, kw,
                       video=args.video, progress=args.progress, seeds=args.seeds,
                       ideal=args.ideal, rules=[r for r in args.rules.split(",") if r],
                       primary=args.primary, batched=args.batched,
                       residual=json.loads(args.residual) if args.residual else None)
    except (ValueError, FileNotFoundError) as e:
        raise SystemExit(f"{prog}: error: {e}")
    print(res["table"])
    print(json.dumps({"out": res["out"], "files": res["files"]}, indent=2))
    return 0
