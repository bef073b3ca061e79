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
              "eval_episodes": np.tile(x, (steps.shape[0], 1)), "eval_steps": evals, "eval_returns": evals,
              "eval_env_returns": evals, "teacher_seeds": (0,) * steps.shape[0]}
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
    assert ("**The paper's 1 distinct claims (1 checks): 1 reproduced on the executed rollouts, 0 on "
            "the evaluated mean policy") in report
    assert PAPER_CURVE_NOTE in report and "evaluated: final steps balanced" in report
    # Every measure is a column; the pointed one (final window) is marked.
    assert "| SOAP outperforms the baseline | **[yes / no]** | yes / no | yes / no | yes / no |" in report
    assert "| 0 | 3 | 4 | yes | infeasible, ESS 1.00 of 40, 11 it. | - |" in report
    assert (tmp_path / "fig2.png").is_file() and (tmp_path / "fig2.svg").is_file()
    json.loads((tmp_path / "summary.json").read_text())


def test_evaluate_claim_on_curves_checks_each_kind() -> None:
    out = evaluate_claim_on_curves("greater", {"a": "x", "b": "y"},
                                   {"executed": {"x": 2.0, "y": 1.0}, "evaluated": {"x": 1.0, "y": 2.0}})
    assert out["executed"][0] is True and out["evaluated"][0] is False


def test_measures_of_a_curve() -> None:
    from soaprl.experiments.claims import measure_per_run

    # Executed: one value per episode; run 0 ramps 0..399, run 1 reaches the cap at episode 50.
    x = np.arange(1, 401, dtype=float)
    v = np.stack([np.arange(400, dtype=float), np.where(x >= 50, 5000.0, 10.0)])
    kw = {"episodes": 400, "window": 40, "cap": 5000.0}
    np.testing.assert_allclose(measure_per_run(v, x, "final", **kw), [379.5, 5000.0])
    np.testing.assert_allclose(measure_per_run(v, x, "auc100", **kw), [49.5, (49 * 10 + 51 * 5000) / 100])
    np.testing.assert_allclose(measure_per_run(v, x, "auc", **kw), v.mean(axis=1))
    # Never at the cap: censored at episodes + 1.
    np.testing.assert_allclose(measure_per_run(v, x, "to_cap", **kw), [401.0, 50.0])
    # Evaluated: points after 0, 10, ..., 400 episodes; AUC is the trapezoid over [0, n].
    xe = np.arange(0, 401, 10, dtype=float)
    ve = np.stack([xe * 10.0, np.full(xe.size, 5000.0)])
    np.testing.assert_allclose(measure_per_run(ve, xe, "auc100", **kw), [500.0, 5000.0])
    np.testing.assert_allclose(measure_per_run(ve, xe, "auc250", **kw), [1250.0, 5000.0])
    np.testing.assert_allclose(measure_per_run(ve, xe, "final", **kw), [3800.0, 5000.0])
    np.testing.assert_allclose(measure_per_run(ve, xe, "to_cap", **kw), [401.0, 0.0])
    with pytest.raises(KeyError, match="unknown measure"):
        measure_per_run(v, x, "median", **kw)


def test_fewer_episodes_to_the_cap_outperforms() -> None:
    from soaprl.experiments.claims import greater, ratio_between

    rng = np.random.default_rng(1)
    fast, slow = 100 + rng.normal(0, 5, 20), 300 + rng.normal(0, 5, 20)
    assert greater({"a": fast, "b": slow}, "a", "b", lower=True)[0]
    assert not greater({"a": slow, "b": fast}, "a", "b", lower=True)[0]
    assert greater({"a": slow, "b": fast}, "a", "b")[0]  # higher is better: slow wins
    # a is ~3x faster, not 4x: a 3.0 margin (needs 4x fewer) fails.
    assert not greater({"a": fast, "b": slow}, "a", "b", margin=3.0, lower=True)[0]
    ok, detail = ratio_between({"a": slow, "b": fast}, "a", "b", 0.3, 0.4, lower=True)
    assert ok and "33%" in detail


def test_a_constant_at_the_cap_is_not_outperformed_without_a_margin() -> None:
    from soaprl.experiments.claims import greater

    # Both curves constant at the cap: no p-value can make one beat the other.
    cap = np.full(10, 5000.0)
    assert not greater({"a": cap, "b": cap}, "a", "b")[0]
    # Without a margin a clear, significant lead holds; a 10% margin the paper never states
    # would turn it down.
    rng = np.random.default_rng(0)
    a, b = 4600 + rng.normal(0, 50, 10), 4300 + rng.normal(0, 50, 10)
    assert greater({"a": a, "b": b}, "a", "b")[0]
    assert not greater({"a": a, "b": b}, "a", "b", margin=0.1)[0]


def _speed_result() -> ExperimentResult:
    """Reuse reaches the cap early, scratch late; both end at the cap. Two teachers."""
    x = np.arange(1, EPISODES + 1)
    xe = np.arange(0, EPISODES + 1, EVERY)

    def runs(at: int, teacher_shift: int) -> tuple[np.ndarray, np.ndarray]:
        at_run = [at + (teacher_shift if j % 2 else 0) for j in range(2 * RUNS)]
        ex = np.stack([np.where(x >= a, 5000.0, 100.0) for a in at_run])
        ev = np.stack([np.where(xe >= a, 5000.0, 100.0) for a in at_run])
        return ex, ev

    reuse, scratch = runs(20, 0), runs(120, -110)
    curves = (_make(Curve(reward="soap", reuse=True), *reuse), _make(Curve(reward="soap"), *scratch))
    curves = tuple(CurveResult(**{**{f.name: getattr(c, f.name) for f in fields(CurveResult)},
                                  "teacher_seeds": tuple(j % 2 for j in range(2 * RUNS))}) for c in curves)
    claims = (Claim("Reuse beats scratch", "greater", {"a": "soap-reuse", "b": "soap"}, measure="auc100",
                    paper="reuse"),
              Claim("Reuse beats scratch, final", "greater", {"a": "soap-reuse", "b": "soap"},
                    paper="reuse-final"))
    config = ExperimentConfig(
        name="t", task="cartpole", figure="3a", title="speed", teaching=TeachingStage(seeds=(0, 1)),
        rl=RLStage(runs=2 * RUNS, episodes=EPISODES, eval_every=EVERY), curves=tuple(c.curve for c in curves),
        claims=claims,
    )
    teaching = {s: {"episodes": [3, 4], "solved": [True, True]} for s in (0, 1)}
    return ExperimentResult(config=config, curves=curves, teaching=teaching)


def test_a_speed_claim_is_judged_on_its_measure_and_per_teacher(tmp_path) -> None:
    s = summarize(_speed_result())
    speed, final = s["claims"]
    assert speed["measure"] == "auc100" and speed["reproduced"] and speed["reproduced_evaluated"]
    # Both end at the cap: the final window cannot tell them apart.
    assert not final["reproduced"] and not final["reproduced_evaluated"]
    assert speed["measures"]["to_cap"]["evaluated"]["reproduced"]
    assert not speed["measures"]["final"]["executed"]["reproduced"]
    # Teacher 1's scratch runs reach the cap at episode 10, before reuse's 20: the claim
    # holds for teacher 0 alone and fails for teacher 1.
    per = s["per_teacher"]
    assert per["0"]["claims"][0]["reproduced"] and not per["1"]["claims"][0]["reproduced"]
    summary = write_report([_speed_result()], tmp_path, title="T", seconds=1.0, backend="local")
    assert summary["claim_counts"]["paper"]["distinct"] == 2
    assert summary["claim_counts"]["per_measure"]["final"]["executed"] == 0
    report = (tmp_path / "report.md").read_text()
    assert "| teacher 0 | teacher 1 |" in report
    assert "| Reuse beats scratch | yes / yes | yes / yes | no / no |" in report


def test_variants_are_counted_apart_from_the_papers_claims() -> None:
    from soaprl.experiments.report import claim_counts

    def claim(ok: bool, paper: str) -> dict:
        m = {"executed": {"reproduced": ok}, "evaluated": {"reproduced": ok}}
        return {"paper": paper, "reproduced": ok, "reproduced_evaluated": ok,
                "measures": {k: m for k in ("final", "auc", "auc100", "auc250", "to_cap")}}

    summaries = [
        {"figure": "2", "variant_of": "", "claims": [claim(True, "x"), claim(False, "x"), claim(True, "y")]},
        {"figure": "2-run1", "variant_of": "2", "claims": [claim(True, "x"), claim(True, "y")]},
    ]
    c = claim_counts(summaries)
    # One paper sentence split into two checks is one claim, and holds only if both do.
    assert c["paper"] == {**c["paper"], "distinct": 2, "checks": 3, "executed": 1}
    assert c["variants"] == {"checks": 2, "executed": 2, "evaluated": 2}
    assert c["checks"]["all"] == 5


def test_the_teaching_table_says_when_reirl_equals_reirlp(tmp_path) -> None:
    from soaprl.objectives.reward import LinearReward
    from soaprl.tasks.cartpole.features import cartpole_reward_features

    spec = cartpole_reward_features()
    w = np.random.default_rng(0).normal(size=spec.n_features)
    for name, v in (("reirl", w), ("reirlp", 2.0 * w)):
        LinearReward(spec, v, "cartpole", method=name).save(tmp_path / f"reward-{name}.json")
    res = _result()
    teaching = {0: {**res.teaching[0], "dir": str(tmp_path),
                    "rewards": {"reirl": "reward-reirl.json", "reirlp": "reward-reirlp.json"}}}
    res = ExperimentResult(config=res.config, curves=res.curves, teaching=teaching)
    write_report([res], tmp_path / "out", title="T", seconds=1.0, backend="local")
    report = (tmp_path / "out" / "report.md").read_text()
    assert "11 it. | - | 1.00000 |" in report and "**REIRL = REIRLp on every seed**" in report
