"""Smoke test of train/rllib_ppo.py (the real command line): one PPO iteration through Ray RLlib.

Needs the ``rllib`` extra (its ray pins gymnasium 1.2.2, so the main venv does not have it):
``make test-rllib`` builds a separate venv with it and runs this file. The mission is escort with
``remove_failed``, so robot 0 is lost and comes back as the new agent ``robot_0_r1`` inside the
tiny 2 s episodes, on the one shared policy.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
KWARGS = json.dumps({"duration": 2.0, "remove_failed": True, "loss_time": 0.5, "return_time": 1.0})


def test_rllib_ppo_one_iteration(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg", RAY_DEDUP_LOGS="0")
    env.pop("RAY_ADDRESS", None)  # a local Ray, whatever cluster the machine has
    proc = subprocess.run(
        [sys.executable, "train/rllib_ppo.py", "--mission", "escort", "--env-kwargs", KWARGS,
         "--iterations", "1", "--num-env-runners", "0", "--num-cpus", "1",
         "--train-batch-size", "100", "--minibatch-size", "100", "--num-epochs", "1",
         "--net-arch", "16", "--seed", "1", "--out", str(out)],
        capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 1
    row = rows[0]
    assert math.isfinite(float(row["episode_return_mean"]))
    assert float(row["num_episodes"]) >= 1
    assert float(row["env_steps_sampled"]) >= 100
    # 6 robots for 20 steps, robot 0 away 5 of them: fewer agent steps than 6 x env steps
    assert 5 * float(row["env_steps_sampled"]) < float(row["agent_steps_sampled"]) \
        < 6 * float(row["env_steps_sampled"])
    assert float(row["time_this_iter_s"]) > 0
    ckpt = out / "checkpoint"
    assert ckpt.is_dir() and any(ckpt.iterdir())
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["mission"] == "escort" and cfg["versions"]["ray"]
