"""The thesis' comparison of NSB with its two baselines, from one run (``nsb-gym compare``).

:func:`run_schemes` drives the same episode (one seed) with each composition, ``"nsb"`` (3.7),
``"layered"`` (3.1.1) and ``"motor_schema"`` (3.1.2), and records the robot's path and its
commanded linear and angular velocities; :func:`compare` draws the move-to-goal figures of
thesis 3.4.2 from them and writes PNGs:

* ``fig3_9_paths.png`` (Fig. 3.9): the three paths from the start to the goal around the
  obstacle with its safety circle (d = 8 cm) and recognition circle (10 cm), (a) whole and (b)
  enlarged near the obstacle;
* ``fig3_11_layered.png``, ``fig3_12_motor_schema.png``, ``fig3_13_nsb.png`` (Figs. 3.11-3.13):
  for each scheme (a) its path, (b) the linear velocity v (cm/s) and (c) the angular velocity
  omega (deg/s) over time, the commands of the unicycle's heading controller.

Plots are in cm, cm/s and deg/s, the thesis' units; the simulation is SI. Needs matplotlib (the
``render`` extra).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .envs.registry import load

__all__ = ["SchemeRun", "run_schemes", "compare", "COMPARISONS", "SCHEMES"]

#: the compositions compared, in the thesis' order of Figs. 3.11-3.13
SCHEMES = ("layered", "motor_schema", "nsb")
#: missions ``compare`` knows how to draw
COMPARISONS = ("move_to_goal",)
_FIGS = {"layered": ("fig3_11_layered.png", "Fig. 3.11, layered control system"),
         "motor_schema": ("fig3_12_motor_schema.png", "Fig. 3.12, motor schema"),
         "nsb": ("fig3_13_nsb.png", "Fig. 3.13, null-space-based control")}
_LABEL = {"layered": "layered", "motor_schema": "motor schema", "nsb": "null-space-based"}
_COLOR = {"layered": "tab:orange", "motor_schema": "tab:green", "nsb": "tab:blue"}


@dataclass
class SchemeRun:
    """One scheme's episode.

    Times (k,) s, positions (k, 2) m, linear v (k,) m/s and angular omega (k,) rad/s commands,
    and the episode's summary (``info`` of its last step).
    """

    method: str
    times: np.ndarray
    positions: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    summary: dict = field(default_factory=dict)


def run_schemes(mission: str = "move_to_goal", seed: int = 0, schemes=SCHEMES,
                **kwargs) -> dict:
    """Run ``mission`` once per scheme with that scheme's expert.

    Its Gymnasium env, reset with ``seed``; ``kwargs`` go to the env. Returns {method:
    :class:`SchemeRun`}.
    """
    mod = load(mission)
    out = {}
    for method in schemes:
        env = mod.GymEnv(**kwargs)
        _, info = env.reset(seed=seed)
        t, p, v, w = [0.0], [env.positions[0].copy()], [0.0], [0.0]
        done = False
        while not done:
            _, _, term, trunc, info = env.step(env.expert_action(method))
            done = term or trunc
            cv, cw = env.sim.embodiment.commands()[:2]
            t.append(env.sim_time)
            p.append(env.positions[0].copy())
            v.append(float(cv[0, 0]))
            w.append(float(cw[0, 0]))
        env.close()
        summary = {k: (float(info[k]) if np.ndim(info[k]) == 0 else info[k])
                   for k in ("min_obstacle_distance", "switches", "goal_time", "success")
                   if k in info}
        out[method] = SchemeRun(method, np.asarray(t), np.asarray(p), np.asarray(v),
                                np.asarray(w), summary)
    return out


def _scene(ax, cfg, enlarged=False):
    """The obstacle, its safety and recognition circles, the goal (cm)."""
    o = 100 * np.asarray(cfg.obstacle)
    g = 100 * np.asarray(cfg.goal)
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(*o, "ks", ms=5, label="obstacle")
    ax.plot(o[0] + 100 * cfg.safe_distance * np.cos(th),
            o[1] + 100 * cfg.safe_distance * np.sin(th), "r--", lw=1,
            label=f"safety circle d = {100 * cfg.safe_distance:g} cm")
    r = cfg.obstacle_activation_range
    if r:
        ax.plot(o[0] + 100 * r * np.cos(th), o[1] + 100 * r * np.sin(th), ":", color="0.6",
                lw=1, label=f"recognized within {100 * r:g} cm")
    ax.plot(*g, "k*", ms=10, label="goal")
    if enlarged:
        w = 100 * (r or cfg.safe_distance) * 1.3
        ax.set_xlim(o[0] - w, o[0] + w)
        ax.set_ylim(o[1] - 0.2 * w, o[1] + w)
    ax.set_aspect("equal")
    ax.set_xlabel("x [cm]")
    ax.set_ylabel("y [cm]")
    ax.grid(alpha=0.3)


def compare(mission: str = "move_to_goal", out: str = "compare_out", seed: int = 0,
            **kwargs) -> dict:
    """Run the three schemes on ``mission`` from one seed and draw the thesis' figures.

    Figs. 3.9 and 3.11-3.13 go as PNGs into ``out``; returns {"files": [paths], "schemes":
    {method: summary}}.
    """
    if mission not in COMPARISONS:
        raise ValueError(f"mission: compare draws {list(COMPARISONS)}, got {mission!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = run_schemes(mission, seed, **kwargs)
    cfg = load(mission).GymEnv(**kwargs).config
    os.makedirs(out, exist_ok=True)
    files = []
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, enlarged in zip(axes, (False, True), strict=True):
        _scene(ax, cfg, enlarged)
        for m, run in runs.items():
            ax.plot(*(100 * run.positions.T), color=_COLOR[m], lw=1.2, label=_LABEL[m])
        ax.plot(*(100 * runs[SCHEMES[0]].positions[0]), "ko", ms=4, label="start")
        ax.set_title(("b) enlargement near the obstacle" if enlarged else
                      "a) paths of the three schemes"))
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"Fig. 3.9: move to goal with an obstacle (seed {seed})")
    fig.tight_layout()
    files.append(os.path.join(out, "fig3_9_paths.png"))
    fig.savefig(files[-1], dpi=120)
    plt.close(fig)
    # one time axis for the three figures: to 3 s after the last scheme reached the goal
    reached = [r.summary.get("goal_time", -1.0) for r in runs.values()]
    t_end = max(r.times[-1] for r in runs.values())
    if all(t >= 0 for t in reached):
        t_end = min(t_end, max(reached) + 3.0)
    for m, run in runs.items():
        name, title = _FIGS[m]
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        _scene(axes[0], cfg)
        axes[0].plot(*(100 * run.positions.T), color=_COLOR[m], lw=1.2)
        axes[0].plot(*(100 * run.positions[0]), "ko", ms=4)
        axes[0].set_title("a) path")
        axes[1].plot(run.times, 100 * run.v, color=_COLOR[m])
        axes[1].set_title("b) linear velocity")
        axes[1].set_xlabel("t [s]")
        axes[1].set_ylabel("v [cm/s]")
        axes[2].plot(run.times, np.rad2deg(run.omega), color=_COLOR[m])
        axes[2].set_title("c) angular velocity")
        axes[2].set_xlabel("t [s]")
        axes[2].set_ylabel("omega [deg/s]")
        for ax in axes[1:]:
            ax.grid(alpha=0.3)
            ax.set_xlim(0.0, t_end)
        s = run.summary
        fig.suptitle(f"{title}: min distance {100 * s['min_obstacle_distance']:.2f} cm, "
                     f"{int(s['switches'])} switches, goal at {s['goal_time']:.1f} s")
        fig.tight_layout()
        files.append(os.path.join(out, name))
        fig.savefig(files[-1], dpi=120)
        plt.close(fig)
    schemes = {m: {k: (v.item() if isinstance(v, np.generic) else v)
                   for k, v in r.summary.items()} for m, r in runs.items()}
    return {"files": files, "schemes": schemes}
