"""REIRL on the Boularias construction: counts, importance weights, feasibility, sampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from soaprl.errors import SoaprlError
from soaprl.objectives.reirl import primal_feasibility, select_eps_scale, solve_dual
from soaprl.objectives.reirl_boularias import (
    BoulariasConfig,
    BoulariasLearner,
    BoulariasPLearner,
    Rollout,
    _truncnorm,
    discounted_counts,
    sample_rollouts,
)
from soaprl.trajectory import Session
from tests.objectives.synth import make_session, small_spec

pytestmark = pytest.mark.timeout(120)


def test_discounted_counts_have_unit_mass_and_pad_with_the_absorbing_state() -> None:
    spec = small_spec()
    rng = np.random.default_rng(0)
    short = rng.uniform(-1, 1, size=(5, 2))
    long = rng.uniform(-1, 1, size=(40, 2))
    for states in (short, long):
        f = discounted_counts(spec, states, horizon=20, gamma=0.9)
        assert f.sum() == pytest.approx(1.0)  # normalised RBFs sum to 1 per step
    g = 0.9 ** np.arange(20)
    assert discounted_counts(spec, short, 20, 0.9)[-1] == pytest.approx(g[5:].sum() / g.sum())
    assert discounted_counts(spec, long, 20, 0.9)[-1] == 0.0  # cut to the horizon, never padded
    # gamma = 1: the per-step mean over the horizon.
    f1 = discounted_counts(spec, short, 20, 1.0)
    assert f1[:-1] == pytest.approx(spec.batch(short).sum(axis=0) / 20)


def test_truncated_normal_draws_and_density_match_scipy() -> None:
    rng = np.random.default_rng(1)
    mean, sigma = np.array([0.7]), 0.5
    lo, hi = np.array([-1.0]), np.array([1.0])
    draws, logs = zip(*(_truncnorm(mean, sigma, lo, hi, rng) for _ in range(4000)), strict=True)
    x = np.concatenate(draws)
    ref = stats.truncnorm((lo - mean) / sigma, (hi - mean) / sigma, loc=mean, scale=sigma)
    assert np.all((x >= -1) & (x <= 1))
    assert stats.kstest(x, ref.cdf).pvalue > 0.01
    assert np.allclose(logs, ref.logpdf(x))


def _rollouts(rng: np.random.Generator, n: int, centre: float, spread: float) -> list[Rollout]:
    out = []
    for _ in range(n):
        length = int(rng.integers(10, 30))
        states = centre + rng.normal(0.0, spread, size=(length, 2))
        out.append(Rollout(np.clip(states, -1, 1), float(rng.normal(-5, 1)), -float(length) * np.log(2)))
    return out


def _problem(learner: BoulariasLearner, seed: int = 0):  # noqa: ANN202
    rng = np.random.default_rng(seed)
    spec = small_spec()
    sessions = [make_session(rng, spec, n_episodes=6) for _ in range(2)]
    rollouts = _rollouts(rng, 30, 0.3, 0.5)
    return learner.problem(sessions, spec, rollouts), sessions, spec, rollouts


def test_uniform_reference_weights_are_the_importance_ratios() -> None:
    learner = BoulariasLearner(BoulariasConfig(horizon=30, gamma=0.95, reference="uniform"))
    (problem, info), _, _, rollouts = _problem(learner)
    log_ratio = np.array([r.log_uniform - r.log_pi for r in rollouts])
    want = np.exp(log_ratio - log_ratio.max())
    assert np.exp(problem.log_q) == pytest.approx(want / want.sum())
    assert info["reference_ess"] == pytest.approx(info["reference_ess_uniform"])
    sampling = BoulariasLearner(BoulariasConfig(horizon=30, gamma=0.95))
    (p2, info2), *_ = _problem(sampling)
    assert np.exp(p2.log_q) == pytest.approx(np.full(30, 1 / 30))
    assert info2["reference_ess"] == pytest.approx(30.0)


def test_reirlp_adds_the_ranked_coach_episodes_beside_the_rollouts() -> None:
    cfg = BoulariasConfig(horizon=30, gamma=0.95)
    (p, _), sessions, _, _ = _problem(BoulariasLearner(cfg))
    (pp, _), *_ = _problem(BoulariasPLearner(cfg))
    coach = sum(len(s.episodes) - 1 for s in sessions)
    assert pp.samples.shape[0] == p.samples.shape[0] + coach
    assert np.allclose(pp.samples[: p.samples.shape[0]], p.samples)
    q = np.exp(pp.log_q)
    assert q.sum() == pytest.approx(1.0)
    # A rollout weighs as much as a COACH episode of average rank.
    assert q[: p.samples.shape[0]].mean() == pytest.approx(q[p.samples.shape[0]:].mean())


def test_feasible_when_the_experts_lie_among_the_samples() -> None:
    learner = BoulariasLearner(BoulariasConfig(horizon=30, gamma=0.95, eps_scale=0.05))
    (problem, _), *_ = _problem(learner)
    # Experts inside the samples' hull: the mean of a few samples.
    inside = problem.__class__(problem.samples, problem.log_q, problem.samples[:5].mean(axis=0), problem.eps)
    assert primal_feasibility(inside)["primal_feasible"] is True
    theta, report = solve_dual(inside, learner.config.solver())
    # A feasible dual has a finite maximum: the default cap lets the ascent reach it.
    assert report["reason"] in ("converged", "settled"), report["reason"]
    assert report["effective_samples"] > 1.0
    # Far outside (a point mass on one feature, mass 1): infeasible at this eps.
    far = np.zeros_like(problem.f_hat)
    far[0] = 1.0
    outside = problem.__class__(problem.samples, problem.log_q, far, problem.eps)
    assert primal_feasibility(outside)["primal_feasible"] is False


def test_config_is_checked() -> None:
    for bad in ({"gamma": 0.0}, {"samples": 0}, {"sampler": "greedy"}, {"reference": "x"},
                {"sigma": -1.0}, {"eps_scale": -1.0}):
        with pytest.raises(SoaprlError):
            BoulariasConfig(**bad)


def _cartpole_session(theta: np.ndarray, init_state: list[float]) -> Session:
    from soaprl.task import get_task

    task = get_task("cartpole")
    spec = task.reward_features()
    rng = np.random.default_rng(0)
    base = make_session(rng, small_spec(), n_episodes=3, task="cartpole")
    states = rng.uniform(-0.05, 0.05, size=(60, spec.state_size))
    episodes = tuple(ep.__class__(index=ep.index, states=states[: 20 * (i + 1)],
                                  actions=np.zeros((20 * (i + 1), 1)),
                                  corrections=np.zeros((20 * (i + 1), 1), dtype=np.int8),
                                  baseline_return=0.0, terminated=i < 2, preference=ep.preference)
                     for i, ep in enumerate(base.episodes))
    return Session(task="cartpole", episodes=episodes, weights=base.weights, w_init=base.w_init,
                   soap_alpha=0.5, policy_theta=theta, psi=None,
                   config={"config": {"env_options": {"init_state": init_state}}},
                   content_hash=f"cp{init_state[-1]}")


def test_rollouts_on_the_cartpole_are_reproducible_from_the_generator() -> None:
    from soaprl.task import get_task

    task = get_task("cartpole")
    session = _cartpole_session(np.zeros((1, task.policy_features().n_features)), [0.0, 0.0, 0.0, 0.01])
    cfg = BoulariasConfig(samples=3, horizon=50)
    a = sample_rollouts(task, session, 3, cfg, 0.3, np.random.default_rng(5))
    b = sample_rollouts(task, session, 3, cfg, 0.3, np.random.default_rng(5))
    c = sample_rollouts(task, session, 3, cfg, 0.3, np.random.default_rng(6))
    assert all(np.array_equal(x.states, y.states) and x.log_pi == y.log_pi for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0].states, c[0].states)
    assert all(1 <= len(r.states) <= 50 and np.isfinite(r.log_pi) for r in a)
    assert np.allclose(a[0].states[0], [0.0, 0.0, 0.0, 0.01])  # the session's teaching start


def test_learns_a_reward_with_diagnostics_and_picks_eps_by_held_out_likelihood() -> None:
    from soaprl.task import get_task

    task = get_task("cartpole")
    spec = task.reward_features()
    n = task.policy_features().n_features
    sessions = [_cartpole_session(np.zeros((1, n)), [0.0, 0.0, 0.0, v]) for v in (0.01, -0.02)]
    cfg = BoulariasConfig(samples=6, horizon=40, max_iter=300, sigma=0.5)
    reward = BoulariasLearner(cfg).learn(sessions, spec)
    d = reward.config["diagnostics"]
    assert d["construction"] == "boularias" and d["n_samples"] == 6 and d["rollouts"] == 6
    assert d["primal_feasible"] in (True, False) and d["effective_samples"] >= 1.0
    assert reward.w_abs is not None and reward.horizon is not None
    again = BoulariasLearner(cfg).learn(sessions, spec)
    assert np.array_equal(reward.w, again.w)  # a function of its sessions and config
    picked = select_eps_scale([sessions], spec, None, scales=(0.1, 1.0), learner=BoulariasLearner(cfg))
    assert picked["chosen"] in (0.1, 1.0) and len(picked["scores"]) == 2
