"""Command line of the ``nsb-gym`` console script.

* ``nsb-gym demo MISSION [--variant V] [--method M] [--seed S] [--out DIR]``: run an expert, write a
  GIF and a thesis-style figure;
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

from .envs.registry import MISSIONS

__all__ = ["main"]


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
            from .training.ppo import main as run
        else:
            from .training.evaluate import main as run
        return run(argv[1:], prog=f"nsb-gym {argv[0]}")
    from . import __version__

    ap = argparse.ArgumentParser(prog="nsb-gym", description="NSB multi-robot missions (Arrichiello 2006)")
    ap.add_argument("--version", action="version", version=f"nsb-gym {__version__}")
    sub = ap.add_subparsers(dest="cmd")
    sub.add_parser("train", help="PPO on a mission, residual on NSB or from scratch (see 'nsb-gym train --help')",
                   add_help=False)
    sub.add_parser("evaluate", help="NSB vs baselines vs PPO runs on the same seeds (see 'nsb-gym evaluate --help')",
                   add_help=False)
    d = sub.add_parser("demo", help="run an expert on a mission; write a GIF and a thesis-style figure")
    d.add_argument("mission", choices=sorted(MISSIONS))
    d.add_argument("--variant", default=None,
                   help="mission variant (default: the mission's first); see 'Variants' per mission")
    d.add_argument("--method", default="nsb", choices=["nsb", "layered", "motor_schema"])
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="demo_out")
    args = ap.parse_args(argv)
    if args.cmd is None:  # a bare nsb-gym: the help, not an error
        ap.print_help()
        return 0
    if args.cmd == "demo" and args.variant is not None:
        from .envs.registry import load

        variants = load(args.mission).GymEnv.scenario_cls.config_cls.VARIANTS
        if args.variant not in variants:
            d.error(f"argument --variant: invalid choice {args.variant!r} for {args.mission} "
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
