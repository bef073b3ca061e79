"""scripts/teacher_study.py: the per-run data it commits rebuild the same report."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from soaprl.experiments.config import builtin_config
from soaprl.experiments.sweep import CurveResult, ExperimentResult

pytestmark = pytest.mark.timeout(300)

ROOT = Path(__file__).resolve().parents[2]


def _script():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("teacher_study", ROOT / "scripts" / "teacher_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _result() -> ExperimentResult:
    cfg = builtin_config("cartpole-fig4b-quick")
    cfg = replace(cfg, rl=replace(cfg.rl, runs=6, episodes=20, eval_every=10),
                  teaching=replace(cfg.teaching, seeds=(0, 1, 2)))
    rng = np.random.default_rng(0)
    curves = []
    for curve in cfg.curves:
        steps = rng.integers(10, 5001, size=(6, 20)).astype(float)
        curves.append(CurveResult(curve=curve, steps=steps, returns=steps, env_returns=steps,
                                  eval_episodes=np.array([0, 10, 20]),
                                  eval_steps=rng.integers(10, 5001, size=(6, 3)).astype(float),
                                  eval_env_returns=np.zeros((6, 3)),
                                  teacher_seeds=tuple(j % 3 for j in range(6))))
    teaching = {s: {"episodes": [10, 20], "solved": [True, True], "reward_diagnostics": {},
                    "cosines": {"reirl|reirlp": 1.0}} for s in (0, 1, 2)}
    return ExperimentResult(config=cfg, curves=tuple(curves), teaching=teaching)


def test_saved_data_rebuild_the_report(tmp_path) -> None:
    ts = _script()
    res = _result()
    ts.save([res], tmp_path, 12.0)
    with np.load(tmp_path / "runs.npz", allow_pickle=False) as data:
        assert all(data[k].dtype == np.uint16 for k in data.files if k.endswith("steps"))
    (loaded,), meta = ts.load(tmp_path)
    assert meta["engine"] >= 4 and meta["job_seconds"] == 12.0
    for a, b in zip(res.curves, loaded.curves, strict=True):
        assert np.array_equal(a.steps, b.steps) and np.array_equal(a.eval_steps, b.eval_steps)
        assert a.teacher_seeds == b.teacher_seeds and a.curve == b.curve
    summary = ts.report(tmp_path, "t")
    text = (tmp_path / "report.md").read_text()
    assert "## Teacher-level verdicts" in text and "engine" in text.split("\n")[6]
    again = json.loads((tmp_path / "summary.json").read_text())
    assert again["teacher_level"] == json.loads(json.dumps(summary["teacher_level"]))
    # REIRL = REIRLp for every teacher (cosine 1): the claims that compare them are not testable.
    assert any(r["executed"] == "not testable" or r["construction"] == "boularias"
               for r in summary["teacher_level"]["paper_claims"]) or not any(
        "reirl" in c.text.lower() for c in res.config.claims)
