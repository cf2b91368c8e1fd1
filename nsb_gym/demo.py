"""Run a mission with an expert, record it, and plot it like the thesis' figures.

``run_expert`` returns a :class:`Trace` (times, positions, task errors); ``plot_trace`` draws
(a) the paths, (b) sigma_b against sigma_b,d, (c) the mission's next task values (variance against
sigma_v,d, or per-robot formation / circle error norms) and (d) every task error norm over time;
``demo`` writes the GIF and the PNG. Needs the ``render`` extra (pygame, matplotlib, imageio).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .envs.registry import load_latest

__all__ = ["Trace", "run_expert", "plot_trace", "demo", "fleet_outcome"]


@dataclass
class Trace:
    """What a demo run records each control step (positions: list of (n_slots, 2) m, NaN for a
    robot out of the arena)."""

    times: list = field(default_factory=list)
    positions: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    barycenter_desired: list = field(default_factory=list)
    extra: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    layout: dict = field(default_factory=dict)
    variant: str = ""  # the variant run (the mission's first when none was asked for)


def _extra(env, snap):
    """The mission's next task values for panel (c), from env 0 of the (B = 1) snapshot."""
    sc = env.scenario
    alive = snap.alive[0]
    if hasattr(sc, "sigma_v"):
        return {"sigma_v": sc.variance.value(snap.positions, alive=snap.alive)[0],
                "sigma_v_d": sc.sigma_v(snap.time)[0]}
    if hasattr(sc, "_e"):
        out = sc._e(snap)
        if len(out) >= 2 and np.ndim(out[1]) == 3:  # (B, n, 2): per-robot vectors
            return {"per_robot": np.linalg.norm(out[1][0][alive], axis=1)}
        if len(out) >= 2:  # (B, n): per-robot scalars
            return {"per_robot": np.abs(out[1][0][alive])}
    return {}


def run_expert(mission: str, variant: str | None = None, method: str = "nsb", seed: int = 0,
               record_every: int = 2, progress: bool = True, **kwargs) -> Trace:
    """Run ``method`` on ``mission``'s newest revision (:func:`~nsb_gym.envs.registry.load_latest`)
    for its whole duration; frames every ``record_every`` steps."""
    mod = load_latest(mission)
    if variant:
        kwargs["variant"] = variant
    env = mod.parallel_env(render_mode="rgb_array" if record_every else None, **kwargs)
    env.reset(seed=seed)
    tr = Trace(variant=str(env.config.variant))
    steps = env.config.max_steps
    if hasattr(env.scenario, "route"):  # MANET: the walls, the base, the goals
        sc = env.scenario
        tr.layout = {"walls": sc._walls, "base": sc.base, "route": sc.route}
    else:  # the static obstacles, for the paths panel
        lay = env.sim.layout
        tr.layout = {"points": lay.points, "point_radius": lay.point_radius,
                     "segments": lay.segments}
    from .media import progress_bar

    bar = progress_bar(steps, f"{mission} ({env.config.variant}, {method})" if progress else None)
    k = 0
    while env.agents:
        _, _, _, _, infos = env.step(env.expert_actions(method))
        info = next(iter(infos.values()))
        snap = env.sim.snap
        tr.times.append(env.sim_time)
        # every slot, NaN while a robot is out of the arena (a lost robot's path has a gap, and
        # slot i stays robot i)
        tr.positions.append(np.where(env.alive[:, None], env._vec.positions[0], np.nan))
        tr.errors.append(dict(info["task_errors"]))
        sb = getattr(env.scenario, "sigma_b", None)
        if hasattr(env.scenario, "reference"):  # a moving barycenter (the vessel fleet)
            sb = env.scenario.reference(np.array([env.sim_time]))[0][0]
        # the ball of a B = 1 view of the batched core is (1, 2): env 0's
        goal = sb if sb is not None else snap.ball
        tr.barycenter_desired.append(np.full(2, np.nan) if goal is None else
                                     np.asarray(goal, float).reshape(-1, 2)[0])
        if "chain" in info:  # MANET: Figs. 5.15-5.16
            tr.extra.append({"robot": np.asarray(env.robot_position, float),
                             "chain": np.asarray(info["chain"]), "hops": int(info["hops"]),
                             "connected": bool(info["connected"])})
        elif "current_estimate" in info:  # the vessel fleet: Figs. 5.9, 5.11-5.12
            tr.extra.append({"current": np.asarray(info["current_estimate"], float),
                             "current_true": np.asarray(env.config.current, float),
                             "headings": np.asarray(info["headings"], float),
                             "closest": float(info["closest_approach"]),
                             "references": env.scenario.ref_positions[0].copy()
                             if env.config.expert == "reference" else None})
        else:
            tr.extra.append(_extra(env, snap))
        if record_every and k % record_every == 0:
            tr.frames.append(env.render())
        tr.info = info
        k += 1
        bar.update(1)
    bar.close()
    env.close()
    return tr


def _error_lines(ax, tr: Trace, t):
    """Every task error against time, each labelled with its unit."""
    from .training.evaluate import task_error_unit

    for name in tr.errors[0]:
        ax.plot(t, [e[name] for e in tr.errors], label=f"{name} [{task_error_unit(name)}]")
    ax.set_ylabel("task error norm (unit in legend)")


def plot_trace(tr: Trace, path: str, title: str = ""):
    """Thesis-style figure of a :class:`Trace` saved to ``path`` (PNG); returns the (closed)
    matplotlib ``Figure``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(tr.times)
    if tr.extra and "current" in tr.extra[0]:
        return _plot_fleet(tr, path, title, plt)
    if tr.extra and "chain" in tr.extra[0]:
        return _plot_manet(tr, path, title, plt)
    fig, ax = plt.subplots(2, 2, figsize=(10, 8))
    lay = tr.layout or {}
    for k, (a, b) in enumerate(np.asarray(lay.get("segments", np.zeros((0, 2, 2))), float)):
        ax[0, 0].plot([a[0], b[0]], [a[1], b[1]], color="tab:blue", lw=3, alpha=0.5,
                      label="obstacle" if k == 0 else None)
    for k, q in enumerate(np.asarray(lay.get("points", np.zeros((0, 2))), float)):
        ax[0, 0].add_patch(plt.Circle(q, float(lay.get("point_radius") or 0.01),
                                      color="tab:blue", alpha=0.5,
                                      label="obstacle" if k == 0 and not len(
                                          lay.get("segments", ())) else None))
    n = max(len(p) for p in tr.positions)
    for i in range(n):
        pts = np.array([p[i] if i < len(p) else [np.nan, np.nan] for p in tr.positions])
        ax[0, 0].plot(pts[:, 0], pts[:, 1], lw=0.8)
        ax[0, 0].plot(*pts[0], "o", color="0.6", label="start" if i == 0 else None)
        ax[0, 0].plot(*pts[-1], "ko", ms=5, label="end" if i == 0 else None)
    bary = np.array([np.nanmean(p, axis=0) for p in tr.positions])
    ax[0, 0].plot(bary[:, 0], bary[:, 1], "k-", lw=2, label="barycenter")
    ax[0, 0].set(xlabel="x [m]", ylabel="y [m]", title="a) paths (a colour per robot)",
                 aspect="equal")
    ax[0, 0].legend(fontsize=7)
    bd = np.array(tr.barycenter_desired)
    for k, c in enumerate("br"):
        ax[0, 1].plot(t, bary[:, k], c, label=f"sigma_b,{'xy'[k]}")
        ax[0, 1].plot(t, bd[:, k], c + "--", label=f"sigma_b,d,{'xy'[k]}")
    ax[0, 1].set(xlabel="t [s]", ylabel="barycenter [m]", title="b) barycenter")
    ax[0, 1].legend(fontsize=7)
    if tr.extra and "sigma_v" in tr.extra[0]:
        sv = np.array([e["sigma_v"] for e in tr.extra])
        svd = np.array([e["sigma_v_d"] for e in tr.extra])
        for k, c in enumerate("br"):
            ax[1, 0].plot(t, sv[:, k], c, label=f"sigma_v,{'xy'[k]}")
            ax[1, 0].plot(t, svd[:, k], c + "--", label=f"sigma_v,d,{'xy'[k]}")
        ax[1, 0].set(xlabel="t [s]", ylabel="variance [m^2]", title="c) variance")
        ax[1, 0].legend(fontsize=7)
    elif tr.extra and "per_robot" in tr.extra[0]:
        m = max(len(e["per_robot"]) for e in tr.extra)
        pr = np.array([np.pad(e["per_robot"], (0, m - len(e["per_robot"])), constant_values=np.nan)
                       for e in tr.extra])
        ax[1, 0].plot(t, pr, lw=0.8, label=[f"robot {i}" for i in range(m)])
        ax[1, 0].set(xlabel="t [s]", ylabel="per-robot error norm [m]",
                     title="c) per-robot error norms")
        ax[1, 0].legend(fontsize=7, ncol=2)
    else:
        ax[1, 0].axis("off")
    _error_lines(ax[1, 1], tr, t)
    ax[1, 1].set(xlabel="t [s]", title="d) task errors by priority")
    # the times a robot left or came back to the arena (the escort's lost robot): the error
    # spikes that follow are the mission's events, not the controller's
    count = np.array([np.isfinite(p[:, 0]).sum() for p in tr.positions])
    for j in np.flatnonzero(np.diff(count)).tolist():
        lost = count[j + 1] < count[j]
        for a in (ax[0, 1], ax[1, 0], ax[1, 1]):
            a.axvline(t[j + 1], color="0.5" if lost else "0.75", ls=":", lw=1,
                      label=("robot lost" if lost else "robot back") if a is ax[1, 1] else None)
    ax[1, 1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def _plot_fleet(tr: Trace, path: str, title: str, plt):
    """The vessel fleet's figure (Figs. 5.9, 5.11-5.12): a) paths (North up, East right), b) the
    barycenter against its trajectory, c) task errors, d) the current estimate against the
    truth, e) the headings; returns the (closed) ``Figure``."""
    t = np.asarray(tr.times)
    fig, ax = plt.subplots(2, 3, figsize=(14, 8))
    P = np.array(tr.positions)  # (T, n, 2) NED
    a0 = ax[0, 0]
    lay = tr.layout or {}
    for k, (a, b) in enumerate(np.asarray(lay.get("segments", np.zeros((0, 2, 2))))):
        a0.plot([a[1], b[1]], [a[0], b[0]], color="saddlebrown", lw=3,
                label="coast" if k == 0 else None)
    for k, q in enumerate(np.asarray(lay.get("points", np.zeros((0, 2))))):
        a0.add_patch(plt.Circle((q[1], q[0]), max(lay.get("point_radius", 10.0), 8.0),
                                color="saddlebrown", label="obstacle" if k == 0 else None))
    for i in range(P.shape[1]):
        a0.plot(P[:, i, 1], P[:, i, 0], lw=0.8, label="vessel paths" if i == 0 else None)
    a0.plot(P[-1, :, 1], P[-1, :, 0], "ko", ms=3, label="final positions")
    a0.plot(P[0, :, 1], P[0, :, 0], "o", color="0.6", ms=3, label="start")
    refs = [e.get("references") for e in tr.extra]
    if refs and refs[0] is not None:
        R = np.array(refs)
        for i in range(R.shape[1]):
            a0.plot(R[:, i, 1], R[:, i, 0], ":", color="0.4", lw=0.7,
                    label="reference points" if i == 0 else None)
    bary = P.mean(axis=1)
    a0.plot(bary[:, 1], bary[:, 0], "k-", lw=2, label="barycenter")
    a0.set(xlabel="e [m]", ylabel="n [m]", title="a) paths (North up)", aspect="equal")
    a0.legend(fontsize=7, loc="lower right")
    bd = np.array(tr.barycenter_desired)
    for k, c in enumerate("br"):
        ax[0, 1].plot(t, bary[:, k], c, label=f"sigma_b,{'ne'[k]}")
        ax[0, 1].plot(t, bd[:, k], c + "--", label=f"sigma_b,d,{'ne'[k]}")
    ax[0, 1].set(xlabel="t [s]", ylabel="barycenter [m]", title="b) barycenter")
    ax[0, 1].legend(fontsize=7)
    _error_lines(ax[0, 2], tr, t)
    ax[0, 2].set(xlabel="t [s]", title="c) task errors by priority")
    ax[0, 2].legend(fontsize=7)
    w = np.array([e["current"] for e in tr.extra])
    w0 = tr.extra[0]["current_true"]
    for k, c in enumerate("brg"):
        ax[1, 0].plot(t, w[:, k], c, label=f"w_hat,{k + 1}")
        ax[1, 0].axhline(w0[k], color=c, ls="--", lw=0.8)
    ax[1, 0].set(xlabel="t [s]", ylabel="current estimate [N]",
                 title="d) current estimate (dashed: true)")
    ax[1, 0].legend(fontsize=7)
    ax[1, 1].plot(t, np.array([e["headings"] for e in tr.extra]), lw=0.8)
    ax[1, 1].set(xlabel="t [s]", ylabel="heading [rad]", title="e) headings")
    ax[1, 2].axis("off")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def _plot_manet(tr: Trace, path: str, title: str, plt):
    """MANET's figure (Figs. 5.15-5.16): six snapshots of the antennas (red, numbered), the robot
    (blue), the base (star), the goals (x), the walls and the virtual chain; then the hop count
    and the bridge over time, and the task errors; returns the (closed) ``Figure``."""
    t = np.asarray(tr.times)
    lay = tr.layout
    fig, ax = plt.subplots(2, 4, figsize=(16, 8))
    picks = np.linspace(0, len(t) - 1, 6).round().astype(int)
    for a, k in zip(ax.flat[:6], picks, strict=True):
        for w in lay["walls"]:
            a.plot(w[:, 0], w[:, 1], color="0.3", lw=2)
        P = np.asarray(tr.positions[k])
        rob = tr.extra[k]["robot"]
        ch = [int(c) for c in tr.extra[k]["chain"] if c >= 0 and c < len(P)]
        line = np.vstack([lay["base"]] + [P[c] for c in ch])
        a.plot(line[:, 0], line[:, 1], "-", color="0.6", lw=0.8)
        a.plot(P[:, 0], P[:, 1], "o", color="tab:red", ms=4)
        for i, q in enumerate(P):
            a.annotate(str(i + 1), q, fontsize=6, xytext=(2, 2), textcoords="offset points")
        a.plot(*rob, "o", color="tab:blue", ms=6)
        a.plot(*lay["base"], "k*", ms=10)
        a.plot(lay["route"][:, 0], lay["route"][:, 1], "kx")
        ok = "" if tr.extra[k]["connected"] else " (no bridge)"
        a.set(title=f"t = {t[k]:.1f} s{ok}", aspect="equal", xlabel="x [m]", ylabel="y [m]")
    hops = np.array([e["hops"] for e in tr.extra])
    ax[1, 2].plot(t, hops, "k-", label="hops base -> robot")
    ax[1, 2].plot(t, np.array([e["connected"] for e in tr.extra], float), "g-", label="bridge")
    ax[1, 2].set(xlabel="t [s]", ylabel="hops (count); bridge (1: up, 0: down)",
                 title="hops and bridge (5.15)")
    ax[1, 2].legend(fontsize=7)
    _error_lines(ax[1, 3], tr, t)
    ax[1, 3].set(xlabel="t [s]", title="task errors", yscale="symlog")
    ax[1, 3].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def demo(mission: str, variant: str | None = None, out: str = "demo_out", method: str = "nsb",
         seed: int = 0, fps: int = 10) -> dict:
    """Run the expert on ``mission`` and write ``<out>/<mission>_<variant>_<method>.gif`` and
    ``.png`` (``variant``: the variant run, the mission's first when None)."""
    from .media import save_gif

    os.makedirs(out, exist_ok=True)
    every = 2 if mission != "manet" else 5  # MANET runs 800-2000 steps: a frame every 1.5 s
    tr = run_expert(mission, variant, method=method, seed=seed, record_every=every)
    name = f"{mission}_{tr.variant}_{method}"  # the variant's own name, as in the log
    gif = os.path.join(out, name + ".gif")
    png = os.path.join(out, name + ".png")
    save_gif(gif, tr.frames, 1000.0 * 2 / fps, desc=f"writing {name}.gif")
    plot_trace(tr, png, title=f"{mission} ({tr.variant}), {method}, seed {seed}")
    final = {k: round(v, 4) for k, v in tr.errors[-1].items()}
    from .envs.registry import latest_id

    res = {"id": latest_id(mission), "variant": tr.variant, "gif": gif, "figure": png,
           "final_errors": final, "collisions": tr.info["collisions"],
           "success": tr.info["success"]}
    if tr.extra and "current" in tr.extra[0]:
        res["thesis_outcome"] = fleet_outcome(tr)
    return res


def fleet_outcome(tr: Trace) -> dict:
    """The vessel fleet's thesis outcome (5.1.5, issue 23) of a demo run: each criterion, its
    value and whether it is met; ``met``: all of them."""
    ex, info = tr.extra, tr.info
    closest = min(e["closest"] for e in ex)
    w, w_hat = ex[-1]["current_true"], ex[-1]["current"]
    against = np.arctan2(-w_hat[1], -w_hat[0])
    dpsi = np.degrees(np.abs((ex[-1]["headings"] - against + np.pi) % (2 * np.pi) - np.pi).max())
    cur = float(np.linalg.norm(w_hat - w) / np.linalg.norm(w))
    errs = tr.errors[-1]
    crit = {"closest approach > 30 m": (round(closest, 1), closest > 30.0),
            "no contact": (int(info["collisions"]), info["collisions"] == 0),
            "final barycenter error < 10 m": (round(errs["barycenter"], 1),
                                              errs["barycenter"] < 10.0),
            "final formation error < 5 m": (round(errs["formation"], 1), errs["formation"] < 5.0),
            "current estimate within 5 %": (round(100 * cur, 1), cur < 0.05),
            "headings within 15 deg of against the current": (round(float(dpsi), 1),
                                                              dpsi < 15.0)}
    return {"criteria": {k: {"value": v, "met": bool(ok)} for k, (v, ok) in crit.items()},
            "met": all(ok for _, ok in crit.values())}
