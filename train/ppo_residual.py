#!/usr/bin/env python
"""Train PPO on an nsb_gym mission, as a residual on the NSB expert or from scratch.

    python train/ppo_residual.py --env nsb_gym/RigidFormation-v0 [--variant hard] [--timesteps N]
        [--n-envs K] [--seed S] [--out DIR] [--residual-scale X --project null|none | --no-residual]

Same as ``nsb-gym train``; ``--help`` lists every option. The code is
:mod:`nsb_gym.training.ppo`.
"""

import sys

from nsb_gym.training.ppo import main

if __name__ == "__main__":
    sys.exit(main())
