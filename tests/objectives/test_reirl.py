"""REIRL and REIRLp: the dual, its gradient, the stopping rule, and what they recover."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.learners import get_learner
from soaprl.objectives.reirl import (
    TRACE_POINTS,
    ReirlConfig,
    ReirlProblem,
    build_problem,
    preference_ranks,
    primal_feasibility,
    solve_dual,
    thin_trace,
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


def test_eps_is_the_per_trajectory_hoeffding_bound() -> None:
    spec = small_spec()
    rng = np.random.default_rng(20)
    sessions = [make_session(rng, spec, n_episodes=n) for n in (8, 11)]
    problem, t_ref = build_problem(sessions, spec, ReirlConfig(), use_preferences=False)
    phi = np.concatenate([spec.batch(ep.states) for s in sessions for ep in s.episodes])
    horizon = max(s.episodes[-1].length for s in sessions)
    # Boularias et al.: (b_i - a_i) x H x sqrt(-ln(1 - delta) / (2 n)), n = 2 experts.
    expected = (phi.max(0) - phi.min(0)) * horizon * np.sqrt(-np.log(0.95) / 4.0) / t_ref
    np.testing.assert_allclose(problem.eps, expected, rtol=1e-12)
    half, _ = build_problem(sessions, spec, ReirlConfig(eps_scale=0.5), use_preferences=False)
    np.testing.assert_allclose(half.eps, 0.5 * expected, rtol=1e-12)
    wide, _ = build_problem(sessions, spec, ReirlConfig(delta=0.5), use_preferences=False)
    assert np.all(wide.eps >= problem.eps) and np.any(wide.eps > problem.eps)


def test_primal_feasibility_is_the_distance_to_the_eps_box() -> None:
    samples = np.array([[0.0, 0.0], [1.0, 0.0]])
    log_q = np.log([0.5, 0.5])
    inside = ReirlProblem(samples, log_q, np.array([0.3, 0.05]), np.array([0.1, 0.1]))
    out = primal_feasibility(inside)
    assert out["primal_feasible"] is True and out["hull_gap"] == pytest.approx(0.0, abs=1e-9)
    # No mixture has a second coordinate above 0: the box around 0.3 is missed by 0.3 - 0.1.
    outside = ReirlProblem(samples, log_q, np.array([0.5, 0.3]), np.array([0.1, 0.1]))
    out = primal_feasibility(outside)
    assert out["primal_feasible"] is False and out["hull_gap"] == pytest.approx(0.2, abs=1e-9)


def test_ess_trace_starts_uniform_and_ends_at_the_reported_value() -> None:
    rng = np.random.default_rng(21)
    samples = rng.random((12, 4))
    f_hat = samples.max(axis=0) + 0.5  # outside the hull: P collapses along the ascent
    problem = ReirlProblem(samples, np.log(np.full(12, 1 / 12)), f_hat, np.zeros(4))
    _, report = solve_dual(problem, ReirlConfig(max_iter=1000, p_tol=0))
    trace = report["ess_trace"]
    assert trace[0] == [0, pytest.approx(12.0)]
    assert trace[-1][0] == report["iterations"] == 1000
    assert trace[-1][1] == pytest.approx(report["effective_samples"])
    assert len(trace) <= TRACE_POINTS and trace[-1][1] < 2.0
    iters = [t[0] for t in trace]
    assert iters == sorted(set(iters))
    assert thin_trace([1.0, 2.0, 3.0]) == [[0, 1.0], [1, 2.0], [2, 3.0]]


def test_diagnostics_go_into_the_reward_config() -> None:
    spec = small_spec()
    rng = np.random.default_rng(22)
    sessions = [make_session(rng, spec), make_session(rng, spec, start=(0.9, -0.9))]
    reward = get_learner("reirlp").learn(sessions, spec)
    d = reward.config["diagnostics"]
    assert d["primal_feasible"] in (True, False) and d["hull_gap"] >= 0
    assert d["iterations"] == reward.config["stop"]["iterations"]
    assert d["subgradient_norm"] == reward.config["stop"]["subgradient_norm"]
    assert d["eps"]["n_experts"] == 2 and d["eps"]["delta"] == 0.05 and d["eps"]["scale"] == 1.0
    assert d["eps"]["horizon"] == max(s.episodes[-1].length for s in sessions)
    assert d["ess_per_iteration"][-1][1] == pytest.approx(d["effective_samples"])
    # The stored file round-trips the diagnostics as plain JSON.
    from soaprl.objectives.reward import LinearReward

    assert LinearReward.from_dict(reward.to_dict()).config["diagnostics"] == d


def test_fixed_budget_runs_its_steps_and_ignores_convergence() -> None:
    problem = random_problem(np.random.default_rng(7))
    cfg = ReirlConfig(solver="fixed", fixed_step=0.05, fixed_iter=37)
    theta, report = solve_dual(problem, cfg)
    assert report["iterations"] == 37 and report["reason"] == "fixed budget"
    # The same steps by hand: theta += step * (f_hat - E_P[f] - eps sign(theta)).
    ref = np.zeros(problem.f_hat.size)
    for _ in range(37):
        ref = ref + 0.05 * problem.gradient(ref)
    np.testing.assert_allclose(theta, ref)
    with pytest.raises(SoaprlError, match="solver"):
        ReirlConfig(solver="newton")
    with pytest.raises(SoaprlError, match="fixed_step"):
        ReirlConfig(fixed_step=0.0)


def test_leave_one_session_out_scores_and_picks_one_eps_for_every_seed() -> None:
    from soaprl.objectives.reirl import ReirlLearner, heldout_log_likelihood, select_eps_scale

    spec = small_spec()
    seeds = [[make_session(np.random.default_rng(10 * s + i), spec) for i in range(2)] for s in range(2)]
    # A huge eps learns w = 0: every held-out episode equally likely, ln(1 / episodes).
    zero = heldout_log_likelihood(seeds[0], spec, ReirlLearner(ReirlConfig(eps_scale=1e6)))
    assert zero == pytest.approx(np.log(1.0 / len(seeds[0][0].episodes)))
    picked = select_eps_scale(seeds, spec, ReirlConfig(), scales=(0.0, 0.1, 1e6))
    assert picked["scales"] == [0.0, 0.1, 1e6] and len(picked["scores"][0]) == 2
    # Episodes drift towards the true goal and the last is best: a learned reward explains
    # the held-out expert better than the zero reward does.
    assert picked["chosen"] != 1e6
    totals = [sum(r) for r in picked["scores"]]
    assert max(totals) > totals[2]
    with pytest.raises(SoaprlError, match="two sessions"):
        heldout_log_likelihood(seeds[0][:1], spec, ReirlLearner())


def test_one_sample_gives_the_zero_reward_not_a_step_of_one_over_zero() -> None:
    # One non-expert episode: ln Z is constant, the dual linear; the old solver took a step of
    # 1 / 1e-300 and wrote inf weights (found on a 2-episode Pendulum session).
    rng = np.random.default_rng(0)
    problem = ReirlProblem(samples=rng.random((1, 6)), log_q=np.zeros(1), f_hat=rng.random(6),
                           eps=np.full(6, 1e-3))
    theta, report = solve_dual(problem, ReirlConfig())
    assert np.all(theta == 0.0) and report["reason"].startswith("no contrast")


def _lse_cases() -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    cases = [np.array([0.0]), np.array([3.0, 3.0]), np.array([-1e300, 0.0]), np.array([700.0, -700.0, 5.0])]
    for n in (2, 3, 17, 200, 5001):
        for scale in (1e-3, 1.0, 50.0, 1e4):
            x = rng.normal(0.0, scale, n)
            cases.append(x)
            cases.append(np.round(x))  # ties at the maximum
    return cases


def test_logsumexp_is_accurate():
    import math

    from soaprl.objectives.reirl import logsumexp

    for x in _lse_cases():
        m = float(x.max())
        want = m + math.log(math.fsum(np.exp(x - m)))  # an exactly rounded sum
        assert abs(logsumexp(x) - want) <= 4 * np.spacing(max(abs(want), 1.0)), x[:5]


def test_logsumexp_is_scipys_to_the_bit():
    # REIRL's own logsumexp copies scipy 1.17's arithmetic: the committed studies' rewards were
    # learned with scipy's, and a last-bit change would move every REIRL curve.
    import scipy
    from scipy.special import logsumexp as scipy_lse

    from soaprl.objectives.reirl import logsumexp

    if not scipy.__version__.startswith("1.17."):
        pytest.skip(f"the copy follows scipy 1.17's logsumexp; scipy {scipy.__version__} is installed")
    for x in _lse_cases():
        assert logsumexp(x) == float(scipy_lse(x)), x[:5]
