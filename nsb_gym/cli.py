"""Command line: ``nsb-gym demo MISSION [--variant V] [--method M] [--seed S] [--out DIR]``."""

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
    ap = argparse.ArgumentParser(prog="nsb-gym", description="NSB multi-robot missions (Arrichiello 2006)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="run an expert on a mission; write a GIF and a thesis-style figure")
    d.add_argument("mission", choices=sorted(MISSIONS))
    d.add_argument("--variant", default=None)
    d.add_argument("--method", default="nsb", choices=["nsb", "layered", "motor_schema"])
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="demo_out")
    args = ap.parse_args(argv)
    if args.cmd == "demo":
        from .demo import demo

        res = demo(args.mission, args.variant, out=args.out, method=args.method, seed=args.seed)
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
