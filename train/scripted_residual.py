"""How much room does NSB leave? Hand-written residual rules on the hard rigid formation.

Each rule is a per-agent policy over the observation of ``rigid_formation_v0`` (entries 9-10: the
agent's own formation error e_f, m) fed through :class:`~nsb_gym.wrappers.ResidualNSBParallel`
(scale 0.3), null-projected or not, on the same seeds as NSB:

* ``gain k``: residual = k e_f / (0.3 * 0.4 m/s), i.e. a formation gain raised by about k;
* ``sidestep k``: residual = k * e_f rotated by +90 deg (unit, faded in below 0.1 m), a
  "pass on one side" rule that breaks the head-on approaches of the inversion at 50 s.

The rules are not learned: they bound what a simple learned correction could gain, for reading
the PPO results. ``python train/scripted_residual.py --episodes 20`` prints a markdown table
(mean and 95 % interval of the paired differences to NSB). Like the PPO results it reads, it runs
on the thesis' literal obstacle rule (``--supervisor literal``, the default here); ``--supervisor
default`` uses the mission's two braking levels instead.
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.missions.rigid_formation import LITERAL_OBSTACLE_RULE  # noqa: E402
from nsb_gym.training.evaluate import mean_ci95, run_episode  # noqa: E402

ENV = "nsb_gym/RigidFormation-v0"
EF = slice(9, 11)  # own formation error in the agent observation (see the mission docstring)


class Rule:
    """A per-agent residual rule with the interface ``run_episode`` expects of a policy."""

    def __init__(self, kind, k, project, env_kwargs, scale=0.3):
        self.kind, self.k, self.scale = kind, float(k), float(scale)
        self.label = f"{kind} {k:g} ({project})"
        self.spec = dict(env=ENV, env_kwargs=dict(env_kwargs), multiagent=True,
                         residual=dict(scale=scale, project=project))

    def act(self, obs):
        """Residual actions (n_agents, 2) in [-1, 1] from stacked observations."""
        ef = np.asarray(obs, float)[:, EF]
        if self.kind == "gain":
            a = self.k * ef / (self.scale * 0.4)
        else:
            nrm = np.linalg.norm(ef, axis=1, keepdims=True)
            side = np.c_[-ef[:, 1], ef[:, 0]] / np.maximum(nrm, 1e-9)
            a = self.k * side * np.minimum(nrm / 0.1, 1.0)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def main(argv=None):
    """Command line: evaluate NSB and the rules on the same seeds, print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=100000, help="first evaluation seed")
    ap.add_argument("--variant", default="hard")
    ap.add_argument("--duration", type=float, default=None, help="episode length, s (default: 100)")
    ap.add_argument("--supervisor", choices=["literal", "default"], default="literal",
                    help="obstacle supervisor: the thesis' literal rule or the mission's default")
    args = ap.parse_args(argv)
    seeds = range(args.seed, args.seed + args.episodes)
    kw = {"variant": args.variant}
    if args.supervisor == "literal":
        kw.update(LITERAL_OBSTACLE_RULE)
    if args.duration is not None:
        kw["duration"] = args.duration
    spec = dict(env=ENV, env_kwargs=kw, residual=None)
    keys = ("return", "time_to_success", "collisions", "final_formation")
    base = [run_episode("nsb", spec, s).metrics() for s in seeds]
    rules = [Rule(kind, k, proj, kw) for proj in ("null", "none")
             for kind, k in (("gain", 0.5), ("gain", 1.0), ("sidestep", 0.5), ("sidestep", 1.0))]
    print(f"### {ENV} {args.variant} ({args.supervisor} obstacle supervisor): {args.episodes} "
          f"episodes, seeds {seeds[0]}..{seeds[-1]}\n")
    print("| rule | return | Δ return vs nsb | time to success (s) | Δ time (s) | collisions | "
          "Δ collisions | final formation error (m) |")
    print("|---|---|---|---|---|---|---|---|")

    def row(label, ms):
        cells = [label]
        for k in keys:
            x = [m[k] for m in ms]
            mean, half, _ = mean_ci95(x)
            cells.append(f"{mean:.4g} ± {half:.2g}")
            if k != "final_formation":
                d = [a[k] - b[k] for a, b in zip(ms, base)]
                mean, half, _ = mean_ci95(d)
                cells.append(f"{mean:+.3g} ± {half:.2g}")
        print("| " + " | ".join(cells) + " |", flush=True)

    row("nsb", base)
    for rule in rules:
        row(rule.label, [run_episode(rule.label, spec, s, policy=rule).metrics() for s in seeds])


if __name__ == "__main__":
    main()
