"""REIRL and REIRLp: the dual, its gradient, the stopping rule, and what they recover."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.learners import get_learner
from soaprl.objectives.reirl import (
    ReirlConfig,
    ReirlProblem,
    build_problem,
    preference_ranks,
    solve_dual,
)

from .synth import make_session, small_spec, true_weights


def random_problem(rng: np.random.Generator, n: int = 9, k: int = 6, mass: float = 1.0):
    samples = rng.random((n, k)) * mass
    q = rng.random(n) + 0.1
    return ReirlProblem(samples, np.log(q / q.sum()), rng.random(k) * mass, rng.random(k) * 0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dual_gradient_equals_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    problem = random_problem(rng)
    theta = rng.normal(size=problem.f_hat.shape[0])  # no zero entries: g is smooth here
    grad = problem.gradient(theta)
    h = 1e-6
    fd = np.array([
        (problem.value(theta + h * e) - problem.value(theta - h * e)) / (2 * h)
        for e in np.eye(theta.shape[0])
    ])
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-8)


def test_dual_is_stable_for_long_episodes() -> None:
    # Raw feature sums of 5000-step episodes: exp(theta . f) alone would overflow.
    rng = np.random.default_rng(3)
    problem = random_problem(rng, mass=5000.0)
    theta = rng.normal(size=problem.f_hat.shape[0])
    assert np.isfinite(problem.value(theta))
    assert np.all(np.isfinite(problem.gradient(theta)))


def test_converges_when_the_dual_has_a_maximum() -> None:
    rng = np.random.default_rng(4)
    samples = rng.random((8, 5))
    mix = rng.random(8)
    f_hat = (mix / mix.sum()) @ samples  # inside the samples' hull: a maximum exists
    problem = ReirlProblem(samples, np.log(np.full(8, 1 / 8)), f_hat, np.zeros(5))
    theta, report = solve_dual(problem, ReirlConfig(max_iter=200000, tol=1e-7, p_tol=0))
    assert report["reason"] == "converged", report
    _, grad, p = problem.smooth(theta)
    np.testing.assert_allclose(p @ samples, f_hat, atol=1e-6)


def test_large_eps_gives_zero_reward_and_says_so() -> None:
    rng = np.random.default_rng(5)
    problem = random_problem(rng)
    big = ReirlProblem(problem.samples, problem.log_q, problem.f_hat, np.full(6, 10.0))
    theta, report = solve_dual(big, ReirlConfig())
    assert report["reason"] == "converged" and not np.any(theta)


def test_stopping_rule_is_reported() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(6), spec)
    for cfg in (ReirlConfig(), ReirlConfig(max_iter=2, p_tol=0)):
        reward = get_learner("reirl", cfg).learn([s], spec)
        stop = reward.config["stop"]
        assert stop["reason"] in {"converged", "settled", "stalled", "max_iter"}
        assert 0 <= stop["iterations"] <= cfg.max_iter
        assert np.isfinite(stop["subgradient_norm"])
    assert reward.config["stop"]["reason"] == "max_iter"
    assert reward.scale == pytest.approx(1.0 / max(ep.length for ep in s.episodes))


def test_ranks_follow_eq6() -> None:
    np.testing.assert_array_equal(preference_ranks([0, 1, 1, -1]), [1, 2, 3, 2])
    np.testing.assert_array_equal(preference_ranks([0, -1, -1]), [3, 2, 1])
    # p_0 is forced to 0 whatever was recorded.
    np.testing.assert_array_equal(preference_ranks([1, 1]), preference_ranks([0, 1]))
    assert preference_ranks([0, -1, 1, 1]).min() == 1


def test_reirlp_weights_better_ranked_samples() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(7), spec)
    problem, _ = build_problem([s], spec, ReirlConfig(), use_preferences=True)
    ranks = preference_ranks([ep.preference for ep in s.episodes[:-1]])
    np.testing.assert_allclose(np.exp(problem.log_q), ranks / ranks.sum())


def test_zero_preferences_make_reirlp_equal_reirl() -> None:
    spec = small_spec()
    rng = np.random.default_rng(8)
    sessions = [make_session(rng, spec, preferences="zero", n_episodes=n) for n in (7, 10)]
    a = get_learner("reirl").learn(sessions, spec)
    b = get_learner("reirlp").learn(sessions, spec)
    np.testing.assert_allclose(a.w, b.w, rtol=1e-12, atol=1e-15)
    assert a.config["stop"] == b.config["stop"]


@pytest.mark.parametrize("method", ["reirl", "reirlp"])
@pytest.mark.parametrize("seed", [10, 11, 12])
def test_expert_outranks_every_sample(method: str, seed: int) -> None:
    spec = small_spec()
    rng = np.random.default_rng(seed)
    sessions = [make_session(rng, spec), make_session(rng, spec, start=(0.9, -0.9))]
    reward = get_learner(method).learn(sessions, spec)
    for s in sessions:
        returns = [reward.episode_return(ep.states) for ep in s.episodes]
        assert returns[-1] > max(returns[:-1])
    # And it points the way of the reward that generated the data.
    assert np.corrcoef(reward.w, true_weights(spec))[0, 1] > 0


def test_config_is_checked() -> None:
    with pytest.raises(SoaprlError):
        ReirlConfig(delta=0.0)
    with pytest.raises(SoaprlError):
        ReirlConfig(p_tol=-1.0)
