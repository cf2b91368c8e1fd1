"""The baselines page's script (issue 25, ``benchmarks/baselines.py``) on tiny cases: a row per
expert method with counts in range, the table's columns, the same numbers from the evaluation's
episodes as from ``expert_rates.rates``, and a committed model's row on its training env."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "benchmarks"))
import baselines  # noqa: E402

SEEDS = 3


@pytest.fixture(scope="module")
def move_rows():
    return baselines.expert_rows("move_to_goal", "thesis", SEEDS, seed0=1000)


def test_one_row_per_expert_method_with_counts_in_range(move_rows):
    assert [r["method"] for r in move_rows] == ["nsb", "layered", "motor_schema"]
    for r in move_rows:
        assert r["n"] == SEEDS
        assert 0 <= r["success"] <= SEEDS and 0 <= r["contacts"] <= SEEDS
        assert set(r["errors"]) == {"goal"}  # the obstacle violation is left out
        assert np.isfinite(r["errors"]["goal"]) and r["errors"]["goal"] >= 0
        assert np.isnan(r["time"]) == (r["success"] == 0)
    # the thesis' move to goal: NSB arrives on every seed, in about 10 s (3.4.2); layered later
    nsb, layered = move_rows[0], move_rows[1]
    assert nsb["success"] == SEEDS and 5.0 < nsb["time"] < 20.0
    assert layered["success"] == 0 or layered["time"] > nsb["time"]


def test_the_table_has_the_columns_and_one_line_per_row(move_rows):
    text = baselines.table([("`thesis`", move_rows)])
    lines = text.strip().splitlines()
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    assert head == ["variant", "method", "success", "median time to success (s)",
                    "seeds with contacts", "final goal (m)"]
    assert len(lines) == 2 + len(move_rows)
    assert all(line.count("|") == len(head) + 1 for line in lines)
    assert f"| `thesis` | nsb | {SEEDS}/{SEEDS} |" in text


def test_a_refused_method_is_said_not_faked():
    text = baselines.table([("`v`", [{"method": "layered", "refused": "no such expert"}])])
    assert "| `v` | layered | not run: no such expert |" in text


def test_the_evaluation_episodes_give_the_rates_numbers(move_rows):
    """The models' rows come from the evaluation's episodes, the experts' from the rates loop:
    NSB through both on the same seeds gives the same row."""
    from nsb_gym.training.evaluate import _episodes

    spec = {"env": baselines.latest_id("move_to_goal"), "env_kwargs": {"variant": "thesis"},
            "residual": None}
    eps = _episodes("nsb", spec, list(range(1000, 1000 + SEEDS)), None, True)
    assert baselines.row("nsb", baselines.from_episodes(eps)) == move_rows[0]


def test_the_newest_ids_are_named():
    assert baselines.latest_id("rigid_formation") == "nsb_gym/RigidFormation-v1"
    assert baselines.latest_id("escort") == "nsb_gym/Escort-v2"
    assert baselines.latest_id("vessel_fleet") == "nsb_gym/VesselFleet-v1"
    assert baselines.method_kwargs("vessel_fleet", "layered") == {"reference_method": "layered"}


def test_a_committed_model_gets_a_row_beside_the_experts_of_its_env():
    pytest.importorskip("stable_baselines3")
    paths = [p for p in baselines.committed_models() if "rigid_drift_ppo_null" in p]
    if not paths:
        pytest.skip("results/rigid_drift_ppo_null/model.zip not in this checkout")
    (env, kw, got), = baselines.model_groups(paths)
    assert env == "nsb_gym/RigidFormation-v0" and kw["variant"] == "drift"
    rows = baselines.model_rows(env, kw, got, 2, seed0=1000)
    assert [r["method"] for r in rows[:3]] == ["nsb", "layered", "motor_schema"]
    assert rows[3]["method"].startswith("ppo_residual_null_ma (`results/rigid_drift_ppo_null`)")
    for r in rows:
        assert r["n"] == 2 and 0 <= r["success"] <= 2
        assert set(r["errors"]) == {"barycenter", "formation"}
