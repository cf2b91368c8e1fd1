"""PPO residual training and expert-vs-learned evaluation (needs the ``train`` extra).

The scripts ``train/ppo_residual.py`` and ``train/evaluate.py`` and the ``nsb-gym train`` /
``nsb-gym evaluate`` subcommands all call :func:`nsb_gym.training.ppo.main` and
:func:`nsb_gym.training.evaluate.main`.

:mod:`nsb_gym.training.record` (``nsb-gym record``) writes expert trajectories as Minari datasets
and needs the ``data`` extra instead.
"""
