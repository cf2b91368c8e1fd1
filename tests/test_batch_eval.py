"""Batched evaluation (issue 14): same numbers as one env per seed, seed ranges, the ideal
reference and the scripted counter-current rule."""

from __future__ import annotations

import numpy as np
import pytest

from nsb_gym.training.batch_eval import run_batch
from nsb_gym.training.evaluate import aggregate, evaluate, parse_seeds, run_episode
from nsb_gym.training.rules import make_rule

RF = "nsb_gym/RigidFormation-v0"
KW = {"variant": "drift", "drive": "holonomic", "obs_history": 2, "duration": 3.0}
SPEC = {"env": RF, "env_kwargs": KW, "residual": {"scale": 0.3, "levels": 1}}


def _close(a, b):
    for k in a:
        if isinstance(a[k], float) and np.isnan(a[k]):
            assert np.isnan(b[k]), k
        elif isinstance(a[k], float):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), k
        else:
            assert a[k] == b[k], k


@pytest.mark.parametrize("method", ["nsb", "layered", "zero_residual", "rule"])
def test_batched_episodes_match_single_episodes(method):
    pol = make_rule("counter_current", RF, KW, "null", SPEC["residual"]) if method == "rule" else None
    label = pol.label if pol else method
    eps = run_batch(label, SPEC, [7, 8, 9], policy=pol)
    assert [e.seed for e in eps] == [7, 8, 9]
    for e in (eps[0], eps[2]):
        single = run_episode(label, SPEC, e.seed, policy=pol)
        assert len(e.rewards) == len(single.rewards) == 30
        _close(e.metrics(), single.metrics())


def test_seed_ranges():
    assert parse_seeds("3-6") == [3, 4, 5, 6]
    assert parse_seeds("5") == [5]
    for bad in ("6-3", "a-b", "1-2-3", "-4", ""):
        with pytest.raises(ValueError, match="seeds"):
            parse_seeds(bad)
    with pytest.raises(ValueError, match="consecutive"):
        run_batch("nsb", SPEC, [1, 3])


def test_counter_current_cancels_the_current_unprojected():
    """The scripted observer, unprojected, removes the barycenter offset the current leaves NSB
    with (holonomic disc: its estimate is exact away from contacts)."""
    kw = dict(KW, duration=25.0)
    spec = dict(SPEC, env_kwargs=kw)
    nsb = run_batch("nsb", spec, [0, 1, 2, 3])
    rule = make_rule("counter_current", RF, kw, "none", SPEC["residual"])
    fixed = run_batch(rule.label, spec, [0, 1, 2, 3], policy=rule)
    eb_nsb = np.array([e.metrics()["final_barycenter"] for e in nsb])
    eb_fix = np.array([e.metrics()["final_barycenter"] for e in fixed])
    assert np.all(eb_nsb > 0.04)  # 0.05 m/s current over a unit barycenter gain
    assert np.all(eb_fix < 0.1 * eb_nsb)


def test_rule_errors_are_clear():
    with pytest.raises(ValueError, match="unknown 'greedy'"):
        make_rule("greedy", RF, KW)
    with pytest.raises(ValueError, match="obs_history"):
        make_rule("counter_current", RF, dict(KW, obs_history=0))


def test_evaluate_ideal_reference_and_gap(tmp_path):
    res = evaluate(RF, [], seeds="0-2", out=str(tmp_path / "ev"), methods=["nsb"],
                   env_kwargs=dict(KW, duration=20.0), ideal="open", rules=["counter_current"],
                   video=False, progress=False, residual=SPEC["residual"])
    by = {d["method"]: d for d in res["summary"]}
    assert list(by) == ["nsb", "nsb_ideal", "counter_current (null)", "counter_current (none)"]
    assert by["nsb_ideal"]["gap_recovered_mean"] == pytest.approx(1.0)
    assert by["nsb"]["gap_recovered_mean"] == 0.0
    assert "gap recovered" in res["table"] and "Δ barycenter vs nsb" in res["table"]
    rows = (tmp_path / "ev" / "episodes.csv").read_text().splitlines()
    assert rows[0].startswith("method,seed,return,") and "collisions" in rows[0]
    assert len(rows) == 1 + 4 * 3


def test_aggregate_without_ideal_has_no_gap():
    rows = [{"method": m, "seed": s, "return": float(s + (m == "x")), "final_a": 0.1,
             "collisions": 0, "time_to_success": np.nan, "success": False}
            for m in ("nsb", "x") for s in range(3)]
    by = {d["method"]: d for d in aggregate(rows)}
    assert by["x"]["return_vs_nsb_mean"] == pytest.approx(1.0)
    assert "gap_recovered_mean" not in by["x"]
