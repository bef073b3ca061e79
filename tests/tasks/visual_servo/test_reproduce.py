"""`soaprl reproduce visual-servo`: teaching within 2x of the reference, identical numbers on 1 and 2
workers (the second through the CLI), resuming, figures and report, bad input."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.experiments.jobs import run_teaching, teaching_payload
from soaprl.tasks.visual_servo.experiment import (
    QUICK,
    TAUGHT_FACTOR,
    VisualServoExperiment,
    improved_runs,
    reproduce_visual_servo,
    teaching_runs,
    teaching_view,
)
from tests.conftest import assert_one_line_error, run_cli


def _numbers(summary: dict) -> dict:
    """Everything in a summary that the executor must not change (no times, no paths)."""
    a = summary["analysis"]
    return {"curves": a["curves"], "teaching": a["teaching"], "claims": a["claims"],
            "centre": a["soap_centre"], "fig7b": a["fig7b"]}


def test_each_teaching_run_ends_within_2x_of_the_reference(tmp_path):
    payload = teaching_payload("visual-servo", QUICK.teacher, teaching_runs(QUICK, 0), QUICK.learners)
    job = {"payload": payload, "files": {"out": str(tmp_path / "t")}}
    result = teaching_view(run_teaching(job), tmp_path / "t")
    ref = result["reference_error"]
    assert 0.03 < ref < 0.06
    assert len(result["episodes"]) == 2 and all(2 <= n < 30 for n in result["episodes"])
    assert all(result["solved"])
    for errors, policy_error in zip(result["errors"], result["policy_errors"], strict=True):
        assert errors[-1] <= TAUGHT_FACTOR * ref
        assert policy_error <= TAUGHT_FACTOR * ref  # the final policy alone, no teacher
        assert errors[0] > 5 * ref  # COACH starts from a zero policy, which does not track
    # The second run started from the first run's w, with another teacher seed.
    assert result["session_hashes"][0] != result["session_hashes"][1]
    assert set(result["rewards"]) == {"soap", "reirl", "reirlp"}
    assert all((tmp_path / "t" / name).is_file() for name in result["rewards"].values())


@pytest.mark.processes(2)
def test_quick_reproduction_is_identical_on_one_and_two_workers(tmp_path):
    one = reproduce_visual_servo(tmp_path / "one", quick=True, workers=1, progress=None)
    for name in ("report.md", "summary.json", "fig6.png", "fig6.svg", "fig7a.png", "fig7a.svg",
                 "fig7b.png", "fig7b.svg"):
        assert (tmp_path / "one" / name).is_file(), name
    # Fig. 6: centre and valleys; Fig. 7a: highest return, dip; Fig. 7b: tracking.
    assert one["claims"] == 5 and 0 <= one["claims_reproduced"] <= 5 and one["seconds"] > 0
    report = (tmp_path / "one" / "report.md").read_text()
    assert f"**{one['claims_reproduced']} of 5 claims reproduced on the executed episodes" in report
    claim_lines = [ln for ln in report.splitlines() if ln.startswith("- **") and "reproduced" in ln[:40]]
    assert len(claim_lines) == 5 and "| SOAP |" in report
    # Fig. 7a's claims are checked on both curves; Fig. 6 (the reward) and 7b (executed episodes
    # scored by both rewards, as the paper describes it) on one.
    both = {c["text"]: c["reproduced_evaluated"] for c in one["analysis"]["claims"]}
    assert sum(v is not None for v in both.values()) == 2
    assert sum("(executed / evaluated)" in ln for ln in claim_lines) == 2
    assert one["claims_reproduced_evaluated"] == sum(bool(v) for v in both.values())
    for c in one["analysis"]["curves"].values():
        assert len(c["eval_curve_mean"]) == len(c["eval_episodes"]) and c["eval_episodes"][0] == 0
    assert "REIRL's diagnostics" in report and "effective samples, first -> last" in report
    assert "## Learned rewards: do they point at the image centre?" in report
    checks = one["analysis"]["reward_checks"]
    assert set(checks) == {"0", "1"}
    assert all(set(c) == {"soap", "reirl", "reirlp", "bt"} for c in checks.values())
    curves = one["analysis"]["curves"]
    # The paper's four and soaprl's Bradley-Terry variant beside them (not in the claims).
    assert set(curves) == {"soap", "reirl", "reirlp", "baseline", "bt"} and "| BT |" in report
    assert all(c["runs"] == QUICK.runs and len(c["curve_mean"]) == QUICK.episodes for c in curves.values())

    proc = run_cli("reproduce", "visual-servo", "--quick", "--out", str(tmp_path / "two"),
                   "--workers", "2", "--json", timeout=240)
    assert proc.returncode == 0, proc.stderr
    two = json.loads(proc.stdout)
    assert _numbers(two) == _numbers(one)

    # A rerun into the same directory finds every job done and gives the same numbers.
    again = reproduce_visual_servo(tmp_path / "one", quick=True, workers=1, progress=None)
    assert _numbers(again) == _numbers(one)


def test_the_built_in_configs_are_the_full_and_quick_settings():
    from soaprl.experiments.config import builtin_config
    from soaprl.tasks.visual_servo.experiment import FULL, VARIANTS, experiment_of

    assert experiment_of(builtin_config("visual-servo-paper", "visual-servo")) == FULL
    assert experiment_of(builtin_config("visual-servo-paper-quick", "visual-servo")) == QUICK
    assert FULL.rewards[4:] == VARIANTS  # every variant beside the paper's curves in the full study
    for rewards in (("soap", "baseline"), (*FULL.rewards, "gail"), (*FULL.rewards, "bt")):
        with pytest.raises(SoaprlError, match="the curves are the paper's"):
            reproduce_visual_servo(Path("unused"), experiment=replace(QUICK, rewards=rewards), progress=None)


def test_figure_6_alone_needs_no_rl(tmp_path):
    exp = replace(QUICK, teacher_seeds=(0,), max_episodes=(12, 12))
    s = reproduce_visual_servo(tmp_path, figures=["6"], experiment=exp, progress=None)
    assert s["claims"] == 2 and s["analysis"]["curves"] == {}
    assert (tmp_path / "fig6.png").is_file() and not (tmp_path / "fig7a.png").exists()


def test_improved_runs_criterion():
    returns = np.array([[-100.0] * 10 + [-89.0] * 10, [-100.0] * 10 + [-91.0] * 10])
    assert improved_runs(returns, 10, 0.1).tolist() == [True, False]


def test_bad_input_is_a_one_line_error(tmp_path):
    with pytest.raises(SoaprlError) as exc:
        reproduce_visual_servo(tmp_path, figures=["8"], progress=None)
    assert "\n" not in str(exc.value)
    bad = VisualServoExperiment(runs=0)
    with pytest.raises(SoaprlError):
        reproduce_visual_servo(tmp_path, experiment=bad, progress=None)
    for change in ({"policy": "rbf"}, {"method": "sgd"}):
        bad = replace(QUICK, **change)
        with pytest.raises(SoaprlError) as exc:
            reproduce_visual_servo(tmp_path, experiment=bad, progress=None)
        assert "\n" not in str(exc.value)
    with pytest.raises(SoaprlError):
        reproduce_visual_servo(tmp_path, quick=True, backend="slurm", progress=None)
    assert_one_line_error(run_cli("reproduce", "visual-servo", "--figure", "9", "--out", str(tmp_path)))
    assert_one_line_error(run_cli("reproduce", "visual-servo", "--quick", "--workers", "0",
                                  "--out", str(tmp_path)))


def test_results_file_is_reused_only_for_identical_payloads(tmp_path: Path):
    exp = replace(QUICK, teacher_seeds=(0,), max_episodes=(12, 12), runs=1, episodes=10, window=2)
    a = reproduce_visual_servo(tmp_path, experiment=exp, progress=None)
    b = reproduce_visual_servo(tmp_path, experiment=replace(exp, rl_seed=1), progress=None)
    assert _numbers(a)["teaching"] == _numbers(b)["teaching"]
    curve = [s["analysis"]["curves"]["baseline"]["curve_mean"] for s in (a, b)]
    assert curve[0] != curve[1]


def test_a_constant_reward_ranks_its_centre_at_the_50th_percentile():
    from soaprl.tasks.visual_servo.experiment import center_rank, mid_rank_percentile

    assert center_rank([0.0] * 25)["percentile"] == 50.0
    assert center_rank([3.0] * 25)["percentile"] == 50.0
    assert mid_rank_percentile(np.array([1.0, 2.0, 3.0, 4.0]), 4.0) == 87.5
    # A reward peaked at the centre feature ranks it at the top.
    w = np.zeros(25)
    w[12] = 1.0
    assert center_rank(w)["percentile"] > 99.0


def test_valleys_are_found_where_the_reward_dips_and_nowhere_else():
    from soaprl.tasks.visual_servo.experiment import valleys
    w = np.zeros(25)
    w[12] = 1.0  # high at the centre
    # One dip at the grid point (0.5, -0.5): features are a 5 x 5 grid over [-1, 1].
    grid = np.linspace(-1, 1, 5)
    idx = int(np.argmin([(gx - 0.5) ** 2 + (gy + 0.5) ** 2 for gx in grid for gy in grid]))
    w[idx] = -1.0
    found = valleys(w, [(0.5, -0.5), (-0.5, 0.5)])
    assert found[0]["valley"] and not found[1]["valley"]
    assert not any(v["valley"] for v in valleys(np.zeros(25), [(0.5, -0.5)]))


def test_the_dip_counts_only_beyond_the_baselines():
    from soaprl.tasks.visual_servo.experiment import _dip_then_rise, early_dips

    rng = np.random.default_rng(0)
    x = np.arange(1, 31, dtype=float)
    # Both dip by exploration (first episode unperturbed at -100, then -150), then rise to -50.
    base = np.where(x == 1, -100.0, np.where(x < 10, -150.0, -50.0)) + rng.normal(0, 3, (8, 30))
    same = np.where(x == 1, -100.0, np.where(x < 10, -150.0, -50.0)) + rng.normal(0, 3, (8, 30))
    deep = np.where(x == 1, -100.0, np.where(x < 10, -300.0, -50.0)) + rng.normal(0, 3, (8, 30))
    np.testing.assert_allclose(early_dips(deep, x, 1, 30).mean(), 200.0, atol=10)
    assert not _dip_then_rise(same, base, x, 3, 5, 30)[0]
    assert _dip_then_rise(deep, base, x, 3, 5, 30)[0]
