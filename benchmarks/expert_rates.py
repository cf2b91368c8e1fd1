"""The NSB expert's rates over many seeds, per mission and variant (issue 24's table).

For every mission (but the vessel fleet: ``benchmarks/fidelity_vessel.py``) and variant, the
default NSB expert runs one episode in each of ``--seeds`` envs of one batched env
(``VectorEnv(num_envs=seeds)``, seeds ``seed0 .. seed0 + seeds - 1``, which the tests do not use)
under each configuration of ``--configs``; the table gives:

* success: ``info["success"]`` at the episode's end (its last step);
* median time to success: the sim time from which the success flag held to the end, over the
  successful episodes;
* contacts: seeds with any contact (robot-robot, -obstacle, -ball or -wall) in the episode; in
  kick-to-goal the robot-ball contacts are the kick and are not counted.

Configurations (``--configs``, comma separated): ``soft`` (the v0 ids: today's contacts and the
thesis' expert), ``solid`` (v0 with ``contacts="solid"``), ``stall`` (``solid`` with the stall supervisor,
``stall_escape="tangent"``), ``latest`` (the newest revision's
defaults). Escort is its revision 1 (the escape-window task of issue 17) in
every configuration.

    python benchmarks/expert_rates.py --configs soft,solid [--missions rigid_formation] [--seeds 48]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nsb_gym.envs.core.world import CONTACT_KINDS  # noqa: E402
from nsb_gym.envs.registry import MISSIONS, load, load_latest  # noqa: E402

#: configuration name -> kwargs over the v0 defaults (None: the newest revision's defaults)
CONFIGS = {
    "soft": {},
    "solid": {"contacts": "solid"},
    "stall": {"contacts": "solid", "stall_escape": "tangent"},
    "latest": None,
}


def module_of(mission, config):
    """The env module a configuration runs (escort: revision 1 unless ``latest``)."""
    if CONFIGS[config] is None:
        return load_latest(mission)
    if mission == "escort":
        import importlib

        return importlib.import_module("nsb_gym.envs.escort_v1")
    return load(mission)


def rates(mission, variant, config, seeds, seed0=1000, extra=None, method="nsb", module=None):
    """One episode per env of a ``seeds``-env batch under the expert ``method`` ("nsb",
    "layered", "motor_schema"): dict of (seeds,) arrays ``success``, ``time`` (s the success held
    to the end; NaN if it failed), ``contacts`` (count), and ``errors``, each entry of
    ``info["task_errors"]`` at the episode's end (name -> (seeds,)). ``module``: the env module
    (default: :func:`module_of` the configuration's)."""
    kw = dict(CONFIGS[config] or {}, **(extra or {}))
    module = module or module_of(mission, config)
    env = module.VectorEnv(num_envs=seeds, variant=variant, **kw)
    env.reset(seed=seed0)
    B = seeds
    ended = np.zeros(B, bool)
    success = np.zeros(B, bool)
    since = np.full(B, np.nan)
    contacts = np.zeros(B, np.int64)
    errors: dict = {}
    # the kinds counted: all but the kick's robot-ball contacts
    kinds = [k for k in CONTACT_KINDS if not (mission == "kick_to_goal" and k == "robot_ball")]
    cols = [CONTACT_KINDS.index(k) for k in kinds]
    while not ended.all():
        _, _, term, trunc, info = env.step(env.expert_action(method))
        live = ~ended
        s = np.asarray(info["success"], bool)
        t = np.asarray(info["sim_time"], float)
        turned_on = live & s & np.isnan(since)
        since[turned_on] = t[turned_on]
        since[live & ~s] = np.nan
        contacts[live] = env.sim.world.contacts[live][:, cols].sum(axis=1)
        done = live & (term | trunc)
        success[done] = s[done]
        for k, e in info["task_errors"].items():  # the final infos are this step's
            errors.setdefault(k, np.full(B, np.nan))[done] = np.asarray(e, float)[done]
        ended |= done
    env.close()
    return dict(success=success, time=np.where(success, since, np.nan), contacts=contacts,
                errors=errors)


def variants(mission):
    """The mission's variant names (its config's ``VARIANTS``)."""
    from nsb_gym.envs.core import scenario

    mod = load(mission)
    cls = next(v for v in vars(mod).values() if isinstance(v, type)
               and issubclass(v, scenario.Scenario) and v.config_cls is not None)
    return cls.config_cls.VARIANTS


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", default=",".join(m for m in MISSIONS if m != "vessel_fleet"))
    ap.add_argument("--variants", default=None, help="comma separated (default: all)")
    ap.add_argument("--configs", default="soft,solid")
    ap.add_argument("--seeds", type=int, default=48)
    ap.add_argument("--seed0", type=int, default=1000)
    ap.add_argument("--set", default="", help="extra env kwargs of every run, a Python dict "
                    "literal, e.g. \"{'escape_time': 10.0}\"")
    args = ap.parse_args(argv)
    configs = args.configs.split(",")
    import ast

    extra = ast.literal_eval(args.set) if args.set else {}
    for c in configs:
        if c not in CONFIGS:
            ap.error(f"unknown configuration {c!r}; expected one of {sorted(CONFIGS)}")
    print(f"NSB expert, seeds {args.seed0}..{args.seed0 + args.seeds - 1}, one episode each\n")
    print("| mission | variant | config | success | median time to success s | "
          "seeds with contacts | wall s |")
    print("|---|---|---|---:|---:|---:|---:|")
    for mission in args.missions.split(","):
        vs = args.variants.split(",") if args.variants else variants(mission)
        for v in vs:
            if v not in variants(mission):
                continue
            for c in configs:
                t0 = time.perf_counter()
                r = rates(mission, v, c, args.seeds, args.seed0, extra)
                ok = r["success"]
                med = np.nanmedian(r["time"]) if ok.any() else float("nan")
                print(f"| {mission} | {v} | {c} | {ok.sum()}/{ok.size} | {med:.1f} | "
                      f"{(r['contacts'] > 0).sum()} | {time.perf_counter() - t0:.0f} |",
                      flush=True)


if __name__ == "__main__":
    main()
