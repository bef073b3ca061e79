"""Report, figures and claims on both learning curves (executed and evaluated), from made-up results."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.experiments.claims import evaluate_claim_on_curves
from soaprl.experiments.config import Claim, Curve, ExperimentConfig, RLStage, TeachingStage
from soaprl.experiments.report import (
    PAPER_CURVE_NOTE,
    final_per_run_evaluated,
    summarize,
    write_report,
)
from soaprl.experiments.sweep import CurveResult, ExperimentResult

EPISODES, EVERY, RUNS = 200, 10, 6


def _make(curve: Curve, steps: np.ndarray, evals: np.ndarray) -> CurveResult:
    # Baseline-like runs: every return is the step count, on both curves.
    x = np.arange(0, EPISODES + 1, EVERY)
    values = {"curve": curve, "steps": steps, "returns": steps, "env_returns": steps,
              "eval_episodes": np.tile(x, (RUNS, 1)), "eval_steps": evals, "eval_returns": evals,
              "eval_env_returns": evals, "teacher_seeds": (0,) * RUNS}
    return CurveResult(**{f.name: values[f.name] for f in fields(CurveResult)})


def _curve(reward: str, executed: float, evaluated: float, rng: np.random.Generator) -> CurveResult:
    steps = np.full((RUNS, EPISODES), executed) + rng.normal(0, 5, (RUNS, EPISODES))
    shape = (RUNS, EPISODES // EVERY + 1)
    evals = np.full(shape, evaluated) + rng.normal(0, 5, shape)
    return _make(Curve(reward=reward), steps, evals)


def _result() -> ExperimentResult:
    rng = np.random.default_rng(0)
    # SOAP beats the baseline on the executed rollouts, the baseline wins on the evaluated mean.
    curves = (_curve("soap", 4000.0, 4200.0, rng), _curve("baseline", 3000.0, 5000.0, rng))
    claims = (Claim("SOAP outperforms the baseline", "greater", {"a": "soap", "b": "baseline"}),)
    config = ExperimentConfig(
        name="t", task="cartpole", figure="2", title="test", teaching=TeachingStage(seeds=(0,)),
        rl=RLStage(runs=RUNS, episodes=EPISODES, eval_every=EVERY), curves=tuple(c.curve for c in curves),
        claims=claims,
    )
    diagnostics = {"reirl": {"primal_feasible": False, "effective_samples": 1.0, "n_samples": 40,
                             "iterations": 11}, "reirlp": None}
    teaching = {0: {"episodes": [3, 4], "solved": [True, True], "reward_diagnostics": diagnostics}}
    return ExperimentResult(config=config, curves=curves, teaching=teaching)


def test_evaluated_final_uses_the_evaluations_in_the_final_window() -> None:
    c = _result().curves[0]
    evals = np.arange(EPISODES // EVERY + 1, dtype=float)[None, :].repeat(RUNS, axis=0)
    c = _make(c.curve, c.steps, evals)
    # Window: the last 20 episodes (10%); evaluations after 180, 190 and 200 episodes: indices 18-20.
    np.testing.assert_allclose(final_per_run_evaluated(c, EVERY), np.full(RUNS, 19.0))
    with pytest.raises(SoaprlError, match="evaluations stored"):
        final_per_run_evaluated(c, 7)


def test_claims_and_tables_are_made_on_both_curves(tmp_path) -> None:
    s = summarize(_result())
    soap, base = s["curves"]
    assert soap["final_mean"] == pytest.approx(4000, abs=5)
    assert soap["eval_final_mean"] == pytest.approx(4200, abs=5)
    assert soap["pct_of_baseline"] == pytest.approx(133, abs=1)
    assert soap["eval_pct_of_baseline"] == pytest.approx(84, abs=1)
    (claim,) = s["claims"]
    assert claim["reproduced"] is True and claim["reproduced_evaluated"] is False
    summary = write_report([_result()], tmp_path, title="T", seconds=1.0, backend="local")
    assert summary["claims_reproduced"] == 1 and summary["claims_reproduced_evaluated"] == 0
    report = (tmp_path / "report.md").read_text()
    assert ("**1 of 1 claims reproduced on the executed rollouts, 0 of 1 on the evaluated mean "
            "policy.**") in report
    assert PAPER_CURVE_NOTE in report and "evaluated: final steps balanced" in report
    assert "**reproduced / NOT reproduced**: SOAP outperforms the baseline" in report
    assert "| 0 | 3 | 4 | yes | infeasible, ESS 1.00 of 40, 11 it. | - |" in report
    assert (tmp_path / "fig2.png").is_file() and (tmp_path / "fig2.svg").is_file()
    json.loads((tmp_path / "summary.json").read_text())


def test_evaluate_claim_on_curves_checks_each_kind() -> None:
    out = evaluate_claim_on_curves("greater", {"a": "x", "b": "y"},
                                   {"executed": {"x": 2.0, "y": 1.0}, "evaluated": {"x": 1.0, "y": 2.0}})
    assert out["executed"][0] is True and out["evaluated"][0] is False
