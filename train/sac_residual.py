#!/usr/bin/env python
"""Train SAC (Stable-Baselines3) on an nsb_gym mission, as a residual on the NSB expert or from scratch.

    python train/sac_residual.py --env nsb_gym/RigidFormation-v0 [--variant drift] [--multiagent]
        [--timesteps N] [--n-envs K] [--gradient-steps G] [--config train/configs/FILE.json]

``train/ppo_residual.py`` with ``--algo sac``; ``--help`` lists every option. The code is
:mod:`nsb_gym.training.ppo`.
"""

import sys

from nsb_gym.training.ppo import main

if __name__ == "__main__":
    sys.exit(main(prog="sac_residual.py", defaults={"algo": "sac"}))
