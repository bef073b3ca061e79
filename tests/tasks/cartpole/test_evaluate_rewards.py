"""A small run of the measurement script (one seed, few rollouts)."""

from __future__ import annotations

import json

import pytest

from soaprl.tasks.cartpole.evaluate_rewards import EvalConfig, evaluate, markdown_table


def test_evaluate_smoke(tmp_path) -> None:
    pytest.importorskip("soaprl.teaching")
    cfg = EvalConfig(seeds=(0,), out=str(tmp_path), epic_states=2000, noise_scales=(4.0, 8.0),
                     rollouts_per_scale=2)
    result = evaluate(cfg)
    json.dumps(result, allow_nan=False)
    methods = {r["method"] for r in result["rows"]}
    assert methods == {"soap", "reirl", "reirlp", "perceptron", "bt", "random"}
    for row in result["rows"]:
        assert 0.0 <= row["epic"] <= 1.0
        assert row["rho_other_seeds"] is None  # one seed: no other seeds' episodes
    assert 0.0 <= result["best_fit_epic"] <= 1.0
    assert (tmp_path / "rewards" / "seed0-reirlp.json").exists()
    assert "| soap |" in markdown_table(result)
