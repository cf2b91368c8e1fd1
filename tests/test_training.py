"""Smoke tests of train/ppo_residual.py and train/evaluate.py (the real command lines)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg")
SHORT = json.dumps({"duration": 3.0})


def _run(args, timeout=120):
    out = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=ENV,
                         cwd=ROOT, timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs") / "rf"
    _run(["train/ppo_residual.py", "--env", "nsb_gym/RigidFormation-v0", "--variant", "hard",
          "--env-kwargs", SHORT, "--timesteps", "1200", "--n-envs", "2", "--n-steps", "300",
          "--batch-size", "200", "--n-epochs", "1", "--eval-freq", "600", "--eval-episodes", "1",
          "--checkpoint-freq", "600", "--seed", "3", "--out", str(d), "--no-progress"])
    return d


def test_train_writes_the_run_folder(run_dir):
    for f in ("config.json", "model.zip", "vecnormalize.pkl", "monitor.csv", "summary.json"):
        assert (run_dir / f).is_file(), f
    assert (run_dir / "eval" / "evaluations.npz").is_file()
    assert list((run_dir / "checkpoints").glob("model_*_steps.zip"))
    assert list((run_dir / "checkpoints").glob("model_vecnormalize_*_steps.pkl"))
    assert list((run_dir / "tb").rglob("events.out.tfevents.*"))
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["env"] == "nsb_gym/RigidFormation-v0"
    assert cfg["env_kwargs"] == {"duration": 3.0, "variant": "hard"}
    assert cfg["residual"]["project"] == "null" and cfg["label"] == "ppo_residual_null"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["timesteps"] >= 1200
    # the monitor logged whole episodes of 30 steps (3 s at 0.1 s)
    with open(run_dir / "monitor.csv") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    assert rows and all(int(r["l"]) == 30 for r in rows)


def test_evaluate_on_the_trained_run(run_dir, tmp_path):
    out = tmp_path / "eval"
    text = _run(["train/evaluate.py", "--env", "nsb_gym/RigidFormation-v0", "--model",
                 str(run_dir / "model.zip"), "--episodes", "2", "--out", str(out), "--no-progress"])
    for f in ("results.md", "results.csv", "episodes.csv", "figure.png", "side_by_side.gif"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    table = (out / "results.md").read_text()
    for m in ("nsb", "layered", "motor_schema", "zero_residual", "ppo_residual_null"):
        assert f"| {m} |" in table
    assert "| method | return | Δ return vs nsb | obstacle | barycenter | formation |" in table
    assert "| nsb |" in text
    with open(out / "episodes.csv") as f:
        eps = list(csv.DictReader(f))
    assert len(eps) == 5 * 2
    # the zero residual is the NSB expert, episode by episode
    by = {(r["method"], r["seed"]): r for r in eps}
    for s in ("100000", "100001"):
        assert float(by[("zero_residual", s)]["return"]) == pytest.approx(float(by[("nsb", s)]["return"]), abs=1e-9)


def test_evaluate_a_checkpoint(run_dir, tmp_path):
    from nsb_gym.training.evaluate import evaluate

    ckpt = sorted((run_dir / "checkpoints").glob("model_*_steps.zip"))[0]
    res = evaluate(None, [str(ckpt)], seeds="3-4", out=str(tmp_path / "ck"), methods=["nsb"],
                   env_kwargs={"duration": 3.0, "variant": "hard"}, video=False, progress=False)
    assert [d["method"] for d in res["summary"]] == ["nsb", "ppo_residual_null"]


def test_scratch_and_multiagent_routes(tmp_path):
    from nsb_gym.training.evaluate import evaluate
    from nsb_gym.training.ppo import main

    scratch, multi = tmp_path / "scratch", tmp_path / "ma"
    common = ["--env", "nsb_gym/Escort-v0", "--env-kwargs", json.dumps({"duration": 2.0}),
              "--timesteps", "400", "--n-envs", "1", "--n-steps", "200", "--batch-size", "100",
              "--n-epochs", "1", "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress",
              "--no-tensorboard"]
    assert main(common + ["--no-residual", "--out", str(scratch)]) == 0
    assert main(common + ["--multiagent", "--project", "none", "--out", str(multi)]) == 0
    assert json.loads((scratch / "config.json").read_text())["label"] == "ppo_scratch"
    assert json.loads((multi / "config.json").read_text())["label"] == "ppo_residual_none_ma"
    res = evaluate("nsb_gym/Escort-v0", [str(scratch / "model.zip"), str(multi / "model.zip")],
                   episodes=1, out=str(tmp_path / "ev"), methods=["nsb"], video=False, progress=False)
    labels = [d["method"] for d in res["summary"]]
    assert labels == ["nsb", "ppo_scratch", "ppo_residual_none_ma"]
    assert all(np.isfinite(d["return_mean"]) for d in res["summary"])


def test_cli_reaches_the_same_code():
    text = _run(["-m", "nsb_gym.cli", "train", "--help"])
    assert "nsb-gym train" in text and "--residual-scale" in text and "--no-residual" in text
    text = _run(["-m", "nsb_gym.cli", "evaluate", "--help"])
    assert "nsb-gym evaluate" in text and "--episodes" in text


def test_bad_arguments_are_clear(tmp_path):
    from nsb_gym.training.evaluate import evaluate
    from nsb_gym.training.ppo import main

    with pytest.raises(ValueError, match="not an nsb_gym id"):
        main(["--env", "CartPole-v1", "--timesteps", "10", "--out", str(tmp_path / "x"), "--no-progress"])
    with pytest.raises(ValueError, match="JSON object"):
        main(["--env-kwargs", "[1]", "--timesteps", "10", "--out", str(tmp_path / "y"), "--no-progress"])
    with pytest.raises(ValueError, match="episodes"):
        evaluate("nsb_gym/Escort-v0", [], episodes=0, out=str(tmp_path / "z"))
    with pytest.raises(ValueError, match="methods"):
        evaluate("nsb_gym/Escort-v0", [], episodes=1, out=str(tmp_path / "z"), methods=["greedy"])
    with pytest.raises(FileNotFoundError, match="model not found"):
        evaluate("nsb_gym/Escort-v0", [str(tmp_path / "nowhere" / "model.zip")], episodes=1)
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "model.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="config.json"):
        evaluate("nsb_gym/Escort-v0", [str(tmp_path / "bare" / "model.zip")], episodes=1)


def test_scripted_residual_rules_table():
    out = _run(["train/scripted_residual.py", "--episodes", "2", "--duration", "4"])
    rows = [line for line in out.splitlines() if line.startswith("| ") and "---" not in line]
    assert rows[0].startswith("| rule |") and len(rows) == 1 + 1 + 8
    ret = {r.split("|")[1].strip(): float(r.split("|")[2].split("±")[0]) for r in rows[1:]}
    # a formation-gain residual changes the episode (it is applied, not a no-op) ...
    assert ret["gain 1 (null)"] != ret["nsb"]
    # ... and the NSB row's paired difference to itself is zero
    assert rows[1].split("|")[3].strip().startswith("+0 ")


def test_sac_config_file_and_learning_curve(tmp_path):
    """SAC through the same trainer, options from a --config file (the command line wins), the
    learning curve with the NSB references, and the SAC model evaluated like a PPO one."""
    from nsb_gym.training.evaluate import evaluate
    from nsb_gym.training.ppo import main

    conf = tmp_path / "c.json"
    conf.write_text(json.dumps({"algo": "sac", "env": "nsb_gym/RigidFormation-v0",
                                "env_kwargs": {"variant": "drift", "drive": "holonomic",
                                               "obs_history": 1, "duration": 2.0},
                                "multiagent": True, "levels": 1, "n_envs": 2,
                                "timesteps": 10_000, "learning_starts": 100, "gradient_steps": 1,
                                "sac_batch_size": 64, "ideal": "open"}))
    out = tmp_path / "sac"
    assert main(["--config", str(conf), "--timesteps", "400", "--eval-freq", "0",
                 "--checkpoint-freq", "0", "--no-progress", "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["algo"] == "sac" and cfg["label"] == "sac_residual_null_ma"
    assert cfg["ppo"]["timesteps"] == 400 and cfg["residual"]["levels"] == 1
    assert cfg["ppo"]["gradient_steps"] == 1 and cfg["ideal"] == "open"
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["curve"]["reference"]) == {"nsb", "nsb_open"}
    assert (out / "curve.png").stat().st_size > 0
    lines = (out / "curve.csv").read_text().splitlines()
    assert lines[0] == "agent_steps,q25,median,q75,episodes" and len(lines) > 3
    res = evaluate(None, [str(out / "model.zip")], seeds="5-6", out=str(tmp_path / "ev"),
                   methods=["nsb"], video=False, progress=False)
    assert [d["method"] for d in res["summary"]] == ["nsb", "sac_residual_null_ma"]
    with pytest.raises(ValueError, match="unknown options"):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({"algo": "sac", "learning_rat": 1e-3}))
        main(["--config", str(bad), "--out", str(tmp_path / "b")])


def test_warm_start_continues_a_run(run_dir, tmp_path):
    """--warm-start loads a previous run's policy: before any update, the new model acts as the
    old one; a run of another mission's spaces is refused with a clear error."""
    from stable_baselines3 import PPO

    from nsb_gym.training.ppo import main

    out = tmp_path / "warm"
    args = ["--env", "nsb_gym/RigidFormation-v0", "--variant", "hard", "--env-kwargs", SHORT,
            "--timesteps", "60", "--n-envs", "2", "--n-steps", "30", "--batch-size", "60",
            "--n-epochs", "1", "--learning-rate", "0", "--eval-freq", "0", "--checkpoint-freq", "0",
            "--no-progress", "--no-tensorboard", "--no-curve"]
    assert main(args + ["--warm-start", str(run_dir / "model.zip"), "--out", str(out)]) == 0
    old, new = PPO.load(run_dir / "model.zip"), PPO.load(out / "model.zip")
    for a, b in zip(old.policy.parameters(), new.policy.parameters()):
        assert np.array_equal(a.detach().numpy(), b.detach().numpy())  # lr 0: unchanged
    with pytest.raises(ValueError, match="does not fit"):
        main(["--env", "nsb_gym/Escort-v0", "--env-kwargs", json.dumps({"duration": 1.0}),
              "--timesteps", "20", "--n-envs", "1", "--n-steps", "10", "--batch-size", "10",
              "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress", "--no-curve",
              "--warm-start", str(run_dir / "model.zip"), "--out", str(tmp_path / "bad")])


def test_multiagent_evaluation_counts_whole_episodes(tmp_path):
    """Evaluations during shared-policy training run whole episodes of distinct fixed seeds (not
    robots of one episode), the same at every evaluation, and match the batched evaluator."""
    from nsb_gym.training.callbacks import episode_returns
    from nsb_gym.training.ppo import main

    out = tmp_path / "ma"
    kw = {"duration": 2.0}
    assert main(["--env", "nsb_gym/RigidFormation-v0", "--env-kwargs", json.dumps(kw),
                 "--multiagent", "--n-envs", "2", "--n-steps", "20", "--batch-size", "100",
                 "--n-epochs", "1", "--timesteps", "400", "--eval-freq", "200",
                 "--eval-episodes", "3", "--checkpoint-freq", "0", "--no-progress",
                 "--no-tensorboard", "--no-curve", "--seed", "4", "--out", str(out)]) == 0
    d = np.load(out / "eval" / "evaluations.npz")
    assert d["results"].shape == (2, 3) and np.all(d["ep_lengths"] == 20)
    assert len(set(d["results"][0].round(6))) == 3  # three seeds, three different episodes
    summary = json.loads((out / "summary.json").read_text())
    ref = summary["reference"]
    assert ref["episodes"] == 3
    spec = json.loads((out / "config.json").read_text())
    ret, _ = episode_returns("zero_residual", spec, [10_004, 10_005, 10_006])
    assert ref["zero_residual_return_mean"] == pytest.approx(ret.mean())
    assert (out / "eval" / "best_model.zip").is_file() and (out / "eval" / "vecnormalize.pkl").is_file()


def test_save_spec_writes_the_config_that_load_spec_and_evaluate_read(tmp_path):
    """A model trained outside ``nsb-gym train`` gets its ``config.json`` from ``save_spec``
    (the residual-PPO tutorial wrote it by hand); an unknown id is refused."""
    from nsb_gym.training.common import load_spec, save_spec

    spec = save_spec(str(tmp_path / "run"), "nsb_gym/RigidFormation-v1", {"duration": 2.0},
                     residual={"scale": 0.3}, multiagent=True)
    (tmp_path / "run" / "model.zip").write_bytes(b"")
    assert load_spec(str(tmp_path / "run" / "model.zip")) == spec
    assert spec["env_kwargs"] == {"duration": 2.0} and spec["multiagent"] is True
    with pytest.raises(ValueError):
        save_spec(str(tmp_path / "bad"), "nsb_gym/Rigid-v0")
    assert not (tmp_path / "bad").exists()
