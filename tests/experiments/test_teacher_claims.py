"""Teacher-level claim statistics: contrasts, paired tests, TOST, Holm, "not testable"."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.experiments.claims import contrasts, holm, mean_ci, teacher_means, teacher_test

pytestmark = pytest.mark.timeout(60)


def test_teacher_means_average_each_teachers_runs() -> None:
    order, means = teacher_means(np.array([1.0, 3.0, 10.0, 20.0]), (7, 7, 2, 2))
    assert order == [2, 7] and np.allclose(means, [15.0, 2.0])


def test_contrasts_of_each_check() -> None:
    assert contrasts("greater", {"a": "x", "b": "y", "margin": 0.4}) == [{"x": 1.0, "y": -1.4}]
    assert contrasts("greater", {"a": "x", "b": "y"}, lower=True) == [{"y": 1.0, "x": -1.0}]
    assert len(contrasts("greater_all", {"a": ["p", "q"], "b": ["r"]})) == 2
    lo, hi = contrasts("ratio_between", {"a": "x", "b": "y", "lo": 0.65, "hi": 0.95})
    assert lo == {"x": 1.0, "y": -0.65} and hi == {"y": 0.95, "x": -1.0}


def test_paired_greater_holds_when_every_teacher_agrees_and_not_on_noise() -> None:
    rng = np.random.default_rng(0)
    base = rng.uniform(1000, 4000, 20)  # teachers differ a lot; the difference is steady
    ok = teacher_test("greater", {"a": "a", "b": "b"}, {"a": base + 100 + rng.normal(0, 20, 20), "b": base})
    assert ok["testable"] and ok["p"] < 1e-6 and ok["diff_ci95"][0] > 0
    noise = teacher_test("greater", {"a": "a", "b": "b"}, {"a": base + rng.normal(0, 200, 20), "b": base})
    assert noise["p"] > 0.05 and noise["diff_ci95"][0] < 0 < noise["diff_ci95"][1]


def test_tost_needs_evidence_of_equivalence() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(2000, 3000, 20)
    close = teacher_test("similar", {"a": "a", "b": "b", "tol": 0.1}, {"a": a, "b": a * 1.01})
    assert close["p"] < 0.05
    # Equal means but too noisy to show they are within 10%: TOST fails (no "similar" by default).
    wide = teacher_test("similar", {"a": "a", "b": "b", "tol": 0.1},
                        {"a": a, "b": a * rng.uniform(0.5, 1.5, 20)})
    assert wide["p"] > 0.05
    far = teacher_test("similar", {"a": "a", "b": "b", "tol": 0.1}, {"a": a, "b": a * 1.3})
    assert far["p"] > 0.5


def test_ratio_between_is_an_equivalence_test() -> None:
    b = np.full(20, 1000.0) + np.arange(20)
    inside = teacher_test("ratio_between", {"a": "a", "b": "b", "lo": 0.65, "hi": 0.95},
                          {"a": 0.8 * b + np.linspace(-5, 5, 20), "b": b})
    outside = teacher_test("ratio_between", {"a": "a", "b": "b", "lo": 0.65, "hi": 0.95}, {"a": b, "b": b})
    assert inside["p"] < 0.05 and outside["p"] > 0.5


def test_all_at_one_value_or_a_missing_curve_is_not_testable() -> None:
    cap = np.full(20, 5000.0)
    t = teacher_test("greater", {"a": "a", "b": "b"}, {"a": cap, "b": cap}, cap=5000.0)
    assert not t["testable"] and "at the cap" in t["reason"] and t["p"] is None
    m = teacher_test("greater", {"a": "a", "b": "zz"}, {"a": cap})
    assert not m["testable"] and "zz" in m["reason"]


def test_holm_is_step_down_and_monotone() -> None:
    adj = holm([0.01, 0.04, 0.03, 0.5])
    assert adj == pytest.approx([0.04, 0.09, 0.09, 0.5])
    assert holm([]) == []


def test_mean_ci_covers_the_mean() -> None:
    lo, hi = mean_ci(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 3.182446 * np.std([1, 2, 3, 4], ddof=1) / 2  # t(0.975, 3) x s / sqrt(4)
    assert lo < 2.5 < hi and hi - lo == pytest.approx(2 * half, rel=1e-4)
