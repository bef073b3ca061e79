"""EPIC distance and return rank correlation."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.metrics import (
    TransitionReward,
    baseline_for,
    canonicalize,
    epic_distance,
    epic_to_baseline,
    episode_returns,
    return_rank_correlation,
)
from soaprl.objectives.reward import LinearReward
from soaprl.tasks.cartpole.baseline import cartpole_baseline_reward
from soaprl.tasks.cartpole.features import cartpole_reward_features

from .synth import small_spec

GAMMA = 0.9


@pytest.fixture
def setup():
    rng = np.random.default_rng(0)
    spec = small_spec()
    reward = LinearReward(spec, rng.normal(size=spec.n_features), "synthetic")
    potential = LinearReward(spec, rng.normal(size=spec.n_features), "synthetic")
    states = rng.uniform(-1.5, 1.5, size=(600, 2))
    canon = rng.uniform(-1.5, 1.5, size=(80, 2))
    return reward, potential, states, canon


def test_epic_zero_for_equivalent_rewards(setup) -> None:
    reward, potential, states, canon = setup
    shaped = TransitionReward(
        lambda s, s2: reward.batch(s) + GAMMA * potential.batch(s2) - potential.batch(s)
    )
    kw = {"canon_states": canon, "gamma": GAMMA}
    assert epic_distance(reward, reward, states, **kw) == pytest.approx(0.0, abs=1e-6)
    assert epic_distance(reward, lambda s: 7.5 * reward.batch(s), states, **kw) == pytest.approx(
        0.0, abs=1e-6
    )
    assert epic_distance(reward, lambda s: reward.batch(s) + 3.0, states, **kw) == pytest.approx(
        0.0, abs=1e-6
    )
    assert epic_distance(reward, shaped, states, **kw) == pytest.approx(0.0, abs=1e-6)


def test_epic_maximal_for_negation(setup) -> None:
    reward, _, states, canon = setup
    d = epic_distance(reward, lambda s: -reward.batch(s), states, canon_states=canon)
    assert d == pytest.approx(1.0, abs=1e-9)


def test_epic_between_unrelated_rewards(setup) -> None:
    reward, potential, states, canon = setup
    d = epic_distance(reward, potential, states, canon_states=canon)
    assert 0.05 < d < 0.95
    assert epic_distance(potential, reward, states, canon_states=canon) == pytest.approx(d)


def test_closed_form_matches_monte_carlo(setup) -> None:
    reward, _, states, canon = setup
    lifted = TransitionReward(lambda s, s2: reward.batch(s))
    nxt = np.roll(states, -1, axis=0)
    np.testing.assert_allclose(
        canonicalize(reward, states, nxt, canon, GAMMA),
        canonicalize(lifted, states, nxt, canon, GAMMA),
        atol=1e-10,
    )


def test_epic_refuses_constant_reward(setup) -> None:
    reward, _, states, _ = setup
    with pytest.raises(SoaprlError, match="constant"):
        epic_distance(reward, lambda s: np.ones(len(s)), states)
    with pytest.raises(SoaprlError):
        epic_distance(reward, reward, np.full((10, 2), np.nan))


def test_cartpole_baseline_and_its_distribution() -> None:
    states = np.array([[0, 0, 0, 0], [2.5, 0, 0, 0], [0, 0, -0.3, 0], [-2.3, 1, 0.2, -1]])
    np.testing.assert_array_equal(cartpole_baseline_reward(states), [1, 0, 0, 1])
    base = baseline_for("cartpole")
    drawn = base.states(np.random.default_rng(0), 4000)
    alive = base.reward(drawn).mean()
    assert 0.2 < alive < 0.3  # a quarter of twice the failure box is alive
    spec = cartpole_reward_features()
    reward = LinearReward(spec, np.random.default_rng(1).normal(size=spec.n_features), "cartpole")
    d = epic_to_baseline(reward, np.random.default_rng(2), 4000)
    assert 0.0 <= d <= 1.0


def test_return_rank_correlation() -> None:
    rng = np.random.default_rng(3)
    rollouts = [rng.uniform(-0.1, 0.1, size=(n, 4)) for n in rng.integers(5, 400, size=12)]
    lengths = np.array([len(r) for r in rollouts], dtype=float)
    np.testing.assert_array_equal(episode_returns(cartpole_baseline_reward, rollouts), lengths)
    spec = cartpole_reward_features()
    alive_bonus = LinearReward(spec, np.ones(spec.n_features), "cartpole")  # +1 per step
    assert return_rank_correlation(alive_bonus, cartpole_baseline_reward, rollouts) == (
        pytest.approx(1.0)
    )
    neg = LinearReward(spec, -np.ones(spec.n_features), "cartpole")
    assert return_rank_correlation(neg, cartpole_baseline_reward, rollouts) == pytest.approx(-1.0)
    with pytest.raises(SoaprlError, match="at least 3"):
        return_rank_correlation(neg, alive_bonus, rollouts[:2])
