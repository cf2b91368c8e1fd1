"""Command line of the ``nsb-gym`` console script.

* ``nsb-gym demo MISSION [--variant V] [--method M] [--seed S] [--out DIR]``: run an expert, write a
  GIF and a thesis-style figure;
* ``nsb-gym compare move_to_goal [--seed S] [--out DIR]``: NSB, layered and motor schema on one
  run, Figs. 3.9 and 3.11-3.13 as PNGs (:mod:`nsb_gym.compare`, needs the ``render`` extra);
* ``nsb-gym record MISSION --episodes N [--variant V] [--method M] [--seed S] [--out DIR]
  [--dataset-id ID]``: expert trajectories as a Minari dataset (:mod:`nsb_gym.training.record`,
  needs the ``data`` extra);
* ``nsb-gym train ...``: the options of ``train/ppo_residual.py`` (:mod:`nsb_gym.training.ppo`);
* ``nsb-gym evaluate ...``: the options of ``train/evaluate.py``
  (:mod:`nsb_gym.training.evaluate`).

``train`` and ``evaluate`` need the ``train`` extra.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from ._help import HelpFormatter
from .envs.registry import MISSIONS

__all__ = ["main"]


#: what a user's mistake raises (a bad id, option, value or path): one line, exit 2
_USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError,
                PermissionError)


def _user_errors(cmd: str, run) -> int:
    """``run()``, with a user's mistake printed as one line naming its cause (no traceback)."""
    try:
        return run()
    except _USER_ERRORS as e:
        print(f"nsb-gym {cmd}: error: {e}", file=sys.stderr)
        return 2
    except SystemExit as e:  # a tool's own one-line message (argparse's codes pass through)
        if not isinstance(e.code, str):
            raise
        print(e.code, file=sys.stderr)
        return 2


def main(argv=None) -> int:
    """Entry point of the ``nsb-gym`` console script."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("train", "evaluate"):
        # the training tools own their option parsers; forward everything after the subcommand
        from ._extras import MissingExtra, require

        try:
            require("train", f"nsb-gym {argv[0]}")
        except MissingExtra as e:
            print(f"nsb-gym {argv[0]}: error: {e}", file=sys.stderr)
            return 2
        if argv[0] == "train":
            from .training.ppo import main as train_main

            return _user_errors("train", lambda: train_main(argv[1:], prog="nsb-gym train"))
        from .training.evaluate import main as evaluate_main

        return _user_errors("evaluate", lambda: evaluate_main(argv[1:], prog="nsb-gym evaluate"))
    from . import __version__

    ap = argparse.ArgumentParser(prog="nsb-gym", description="NSB multi-robot missions (Arrichiello 2006)")
    ap.add_argument("--version", action="version", version=f"nsb-gym {__version__}")
    sub = ap.add_subparsers(dest="cmd")
    sub.add_parser("train", help="PPO on a mission, residual on NSB or from scratch (see 'nsb-gym train --help')",
                   add_help=False)
    sub.add_parser("evaluate", help="NSB vs baselines vs PPO runs on the same seeds (see 'nsb-gym evaluate --help')",
                   add_help=False)
    d = sub.add_parser("demo", help="run an expert on a mission; write a GIF and a thesis-style figure",
                       formatter_class=HelpFormatter)
    d.add_argument("mission", choices=sorted(MISSIONS), help="the mission to run")
    d.add_argument("--variant", default=None,
                   help="mission variant (default: the mission's first); see 'Variants' per mission")
    d.add_argument("--method", default="nsb", choices=["nsb", "layered", "motor_schema"],
                   help="the scripted composition driving the robots")
    d.add_argument("--seed", type=int, default=0, help="reset seed")
    d.add_argument("--out", default="demo_out", help="directory of the GIF and the PNG")
    c = sub.add_parser("compare", help="NSB vs layered vs motor schema on one run: the thesis' "
                       "Figs. 3.9 and 3.11-3.13 as PNGs",
                       formatter_class=HelpFormatter,
                       description="Run the move-to-goal mission of thesis 3.4.2 from one seed "
                       "with each composition (NSB, layered, motor schema) and draw Fig. 3.9 "
                       "(the three paths around the obstacle with its safety circle) and Figs. "
                       "3.11-3.13 (per scheme: path, linear velocity v [cm/s] and angular "
                       "velocity omega [deg/s] over time). Needs the 'render' extra.")
    c.add_argument("mission", choices=["move_to_goal"], help="the mission to compare on")
    c.add_argument("--seed", type=int, default=0, help="reset seed (the same for every scheme)")
    c.add_argument("--out", default="compare_out", help="directory of the PNGs")
    r = sub.add_parser("record", help="record expert trajectories as a Minari dataset",
                       formatter_class=HelpFormatter,
                       description="Record whole episodes of a scripted expert on a mission's "
                       "centralized Gymnasium env as a Minari dataset (episode i reset with seed "
                       "SEED + i). Needs the 'data' extra.")
    r.add_argument("mission", choices=sorted(MISSIONS),
                   help="the mission to record (its newest revision, e.g. nsb_gym/Escort-v2)")
    r.add_argument("--episodes", type=int, default=10, help="number of episodes")
    r.add_argument("--variant", default=None,
                   help="mission variant (None: the mission's first)")
    r.add_argument("--method", default="nsb", choices=["nsb", "layered", "motor_schema"],
                   help="the expert whose actions are recorded")
    r.add_argument("--seed", type=int, default=0, help="reset seed of the first episode")
    r.add_argument("--duration", type=float, default=None,
                   help="episode length in simulated s (None: the variant's own)")
    r.add_argument("--out", default=None,
                   help="datasets directory (None: $MINARI_DATASETS_PATH, else ~/.minari/datasets)")
    r.add_argument("--dataset-id", default=None,
                   help="Minari dataset id '(namespace/)name-vN' "
                   "(None: nsb_gym/MISSION/VARIANT-METHOD-vR, R the revision recorded)")
    args = ap.parse_args(argv)
    if args.cmd is None:  # a bare nsb-gym: the help, not an error
        ap.print_help()
        return 0
    if args.cmd in ("demo", "record") and args.variant is not None:
        from .envs.registry import load

        variants = load(args.mission).GymEnv.scenario_cls.config_cls.VARIANTS
        if args.variant not in variants:
            (d if args.cmd == "demo" else r).error(
                f"argument --variant: invalid choice {args.variant!r} for {args.mission} "
                f"(choose from {', '.join(variants)})")
    if args.cmd == "demo":
        from ._extras import MissingExtra, require

        try:
            require("render", "nsb-gym demo")
        except MissingExtra as e:
            d.error(str(e))
        from .demo import demo

        res = demo(args.mission, args.variant, out=args.out, method=args.method, seed=args.seed)
        print(json.dumps(res, indent=2))
        if "thesis_outcome" in res:  # the vessel fleet: the criteria of 5.1.5, said in words
            out = res["thesis_outcome"]
            print(f"thesis outcome (5.1.5): {'met' if out['met'] else 'NOT met'} ("
                  + "; ".join(f"{k}: {v['value']} {'yes' if v['met'] else 'no'}"
                              for k, v in out["criteria"].items()) + ")")
    if args.cmd == "compare":
        from ._extras import MissingExtra, require

        try:
            require("render", "nsb-gym compare")
        except MissingExtra as e:
            c.error(str(e))
        from .compare import compare

        print(json.dumps(compare(args.mission, out=args.out, seed=args.seed), indent=2))
    if args.cmd == "record":
        return _record(args, r)
    return 0


def _record(args, parser) -> int:
    from ._extras import MissingExtra, require

    try:
        require("data", "nsb-gym record")
    except MissingExtra as e:
        parser.error(str(e))
    if args.episodes < 1:
        parser.error(f"argument --episodes: expected an integer >= 1, got {args.episodes}")
    if args.seed < 0:
        parser.error(f"argument --seed: expected an integer >= 0, got {args.seed}")
    from .training.record import record_dataset

    kwargs = {} if args.duration is None else {"duration": args.duration}
    try:
        ds = record_dataset(args.mission, args.episodes, variant=args.variant,
                            method=args.method, seed=args.seed, dataset_id=args.dataset_id,
                            path=args.out, env_kwargs=kwargs, progress=True)
    except (ValueError, FileExistsError) as e:
        parser.error(str(e))
    print(json.dumps({"dataset_id": ds.id, "path": os.path.dirname(str(ds.storage.data_path)),
                      "episodes": ds.total_episodes, "steps": ds.total_steps}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
