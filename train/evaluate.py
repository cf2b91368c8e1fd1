#!/usr/bin/env python
"""Evaluate NSB, the layered and motor-schema baselines, the zero residual and trained PPO runs.

    python train/evaluate.py --env ID --model DIR/model.zip [--model ...] --episodes N --out DIR

Same as ``nsb-gym evaluate``; writes results.md, results.csv, episodes.csv, figure.png and
side_by_side.gif. The code is :mod:`nsb_gym.training.evaluate`.
"""

import sys

from nsb_gym.training.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
