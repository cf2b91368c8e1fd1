"""Expert datasets as Minari datasets: record, reload, replay, the CLI, BC (issue 15)."""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")
pytest.importorskip("jax")

import minari  # noqa: E402

from nsb_gym.cli import main  # noqa: E402
from nsb_gym.training.record import episode_seeds, load, record_dataset  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MISSION, GID, SEED, EPISODES, DURATION = "rigid_formation", "nsb_gym/RigidFormation-v0", 5, 3, 2.0
STEPS = int(round(DURATION / 0.1))


@pytest.fixture(autouse=True)
def _no_home(tmp_path, monkeypatch):
    """Minari's default directory is ~/.minari: point it at a tmp dir in every test."""
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari_default"))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("datasets")
    ds = record_dataset(GID, EPISODES, variant="static_obstacles", method="nsb", seed=SEED,
                        path=path, env_kwargs={"duration": DURATION})
    return ds, path


def test_dataset_reloads_with_env_shapes(recorded, monkeypatch):
    ds, path = recorded
    assert ds.id == "nsb_gym/rigid_formation/static_obstacles-nsb-v0"
    assert os.path.isdir(os.path.join(path, ds.id))  # under the chosen directory
    # minari's own loader, reading the chosen directory
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(path))
    back = minari.load_dataset(ds.id)
    assert back.total_episodes == EPISODES and back.total_steps == EPISODES * STEPS
    env = back.recover_environment()
    osp, asp = env.observation_space, env.action_space
    assert back.observation_space == osp and back.action_space == asp
    for ep in back.iterate_episodes():
        assert ep.observations.shape == (STEPS + 1, *osp.shape)
        assert ep.observations.dtype == np.float32
        assert ep.actions.shape == (STEPS, *asp.shape) and ep.actions.dtype == np.float32
        assert ep.rewards.shape == ep.terminations.shape == ep.truncations.shape == (STEPS,)
        assert np.isfinite(ep.rewards).all()
        assert not ep.terminations.any() and ep.truncations[-1] and not ep.truncations[:-1].any()
        assert all(asp.contains(a) for a in ep.actions)
        assert all(osp.contains(o) for o in ep.observations)
    env.close()


def test_metadata_seeds_method_variant(recorded):
    ds, path = recorded
    ds = load(ds.id, path=path)
    assert episode_seeds(ds) == [SEED + i for i in range(EPISODES)]
    meta = ds.storage.metadata
    assert meta["algorithm_name"] == "nsb_gym/nsb"
    assert "static_obstacles" in meta["description"] and "nsb" in meta["description"]
    assert meta["nsb_gym"] == {"mission": MISSION, "env_id": GID, "variant": "static_obstacles",
                               "method": "nsb", "seeds": [5, 6, 7],
                               "env_kwargs": {"variant": "static_obstacles",
                                              "duration": DURATION}}
    assert ds.env_spec.id == GID
    assert ds.env_spec.kwargs == {"variant": "static_obstacles", "duration": DURATION}


def test_infos_carry_task_errors(recorded):
    ds, _ = recorded
    ep = ds[0]
    errs = ep.infos["task_errors"]
    assert set(errs) == {"obstacle", "barycenter", "formation"}
    for v in errs.values():
        assert v.shape == (STEPS + 1,) and v.dtype == np.float64 and np.isfinite(v).all()
    for k in ("min_separation", "collisions", "success", "sim_time"):
        assert ep.infos[k].shape == (STEPS + 1,)
    np.testing.assert_allclose(ep.infos["sim_time"], 0.1 * np.arange(STEPS + 1), atol=1e-9)


def test_replay_matches_the_expert(recorded):
    """The recovered env, reset with the recorded seed, reproduces the observations, and the
    recorded actions are the NSB expert's at every replayed step."""
    ds, _ = recorded
    seeds = episode_seeds(ds)
    for kind in (False, True):  # the collecting env and the eval env
        env = ds.recover_environment(eval_env=kind)
        assert env.observation_space == ds.observation_space
        assert env.action_space == ds.action_space
        for ep, seed in zip(ds.iterate_episodes([0, 2]), [seeds[0], seeds[2]], strict=True):
            obs, info = env.reset(seed=seed)
            np.testing.assert_array_equal(obs, ep.observations[0])
            for t in range(8):
                np.testing.assert_allclose(env.unwrapped.expert_action("nsb"), ep.actions[t],
                                           rtol=0, atol=1e-6)
                obs, _, _, _, info = env.step(ep.actions[t])
                np.testing.assert_allclose(obs, ep.observations[t + 1], rtol=0, atol=1e-6)
                for k, v in info["task_errors"].items():
                    assert v == pytest.approx(ep.infos["task_errors"][k][t + 1], abs=1e-9)
        env.close()


def test_cli_record_layered(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["record", "escort", "--episodes", "2", "--method", "layered", "--seed", "3",
            "--duration", "1", "--out", str(out), "--dataset-id", "test/escort-layered-v1"]
    assert main(argv) == 0
    assert '"dataset_id": "test/escort-layered-v1"' in capsys.readouterr().out
    ds = load("test/escort-layered-v1", path=out)
    assert ds.total_episodes == 2 and episode_seeds(ds) == [3, 4]
    assert ds.storage.metadata["nsb_gym"]["method"] == "layered"
    assert ds.storage.metadata["nsb_gym"]["variant"] == "thesis"
    env = ds.recover_environment()
    env.reset(seed=3)
    np.testing.assert_allclose(env.unwrapped.expert_action("layered"), ds[0].actions[0], atol=1e-6)
    # the same id again: a clear error before any episode is run
    with pytest.raises(SystemExit) as e:
        main(["record", "escort", "--out", str(out), "--dataset-id", "test/escort-layered-v1"])
    assert e.value.code == 2 and "already exists" in capsys.readouterr().err


def test_cli_bad_options(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["record", "escort", "--method", "bogus", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "argument --method: invalid choice: 'bogus'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["record", "escort", "--variant", "nope", "--out", str(tmp_path)])
    assert "invalid choice 'nope' for escort" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["record", "escort", "--dataset-id", "no_version", "--out", str(tmp_path)])
    assert "not a Minari id" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["record", "escort", "--episodes", "0", "--out", str(tmp_path)])
    assert "--episodes: expected an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "nsb_gym").exists()  # nothing written
    with pytest.raises(ValueError, match=r"unknown expert method 'bogus'"):
        record_dataset("escort", 1, method="bogus", path=tmp_path)


def test_missing_minari_names_the_extra(monkeypatch, capsys):
    import importlib
    import types

    from nsb_gym import _extras

    def imp(name):
        if name.split(".")[0] == "minari":
            raise ModuleNotFoundError(f"No module named {name!r}")
        return importlib.import_module(name)

    monkeypatch.setattr(_extras, "importlib", types.SimpleNamespace(import_module=imp))
    with pytest.raises(SystemExit):
        main(["record", "escort"])
    assert "pip install 'nsb-gym[data]'" in capsys.readouterr().err
    with pytest.raises(_extras.MissingExtra, match="the 'data' extra"):
        record_dataset("escort", 1)


def test_bc_example_smoke(tmp_path, capsys):
    pytest.importorskip("torch")
    spec = importlib.util.spec_from_file_location("bc_from_minari",
                                                  os.path.join(ROOT, "train", "bc_from_minari.py"))
    bc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bc)
    res = bc.main(["--path", str(tmp_path), "--mission", "escort", "--episodes", "2",
                   "--duration", "1.5", "--epochs", "2", "--hidden", "16", "--eval-episodes", "2",
                   "--eval-seed", "100"])
    out = capsys.readouterr().out
    # a mission name records its newest revision (Escort-v2), the dataset's version
    assert "recording nsb_gym/escort/thesis-nsb-v2" in out and "| bc shared (nsb) |" in out
    methods = [d["method"] for d in res["summary"]]
    assert methods == ["nsb", "bc shared (nsb)"]
    assert all(d["episodes"] == 2 and np.isfinite(d["return_mean"]) for d in res["summary"])
    assert np.isfinite(res["train_mse"])
    # a second run loads the recorded dataset instead of recording it again; flat MLP
    res = bc.main(["--path", str(tmp_path), "--mission", "escort", "--arch", "flat", "--epochs",
                   "1", "--hidden", "8", "--eval-episodes", "1", "--eval-seed", "100"])
    assert "recording" not in capsys.readouterr().out
    assert [d["method"] for d in res["summary"]] == ["nsb", "bc flat (nsb)"]
    # evaluation seeds must be held out
    with pytest.raises(SystemExit, match="are in the dataset"):
        bc.main(["--path", str(tmp_path), "--mission", "escort", "--epochs", "1",
                 "--eval-episodes", "1", "--eval-seed", "1"])
