"""Bradley-Terry: the gradient is the loss's, and it recovers a known reward's ranking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.bt import BradleyTerryConfig, bt_loss, comparison_pairs
from soaprl.objectives.learners import get_learner

from .synth import make_session, small_spec, true_weights


def test_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    diffs = rng.normal(size=(12, 6))
    w = rng.normal(size=6)
    _, grad = bt_loss(w, diffs, 0.3)
    h = 1e-6
    numeric = np.array([(bt_loss(w + h * e, diffs, 0.3)[0] - bt_loss(w - h * e, diffs, 0.3)[0]) / (2 * h)
                        for e in np.eye(6)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)
    # Far beyond the data's scale the loss stays finite (no overflow in the logistic).
    loss, grad = bt_loss(1e4 * w, diffs, 0.3)
    assert np.isfinite(loss) and np.all(np.isfinite(grad))


def test_recovers_the_ranking_of_a_known_reward() -> None:
    rng = np.random.default_rng(1)
    spec = small_spec()
    sessions = [make_session(rng, spec, n_episodes=14) for _ in range(3)]
    reward = get_learner("bt", {"absorbing": False, "l2": 0.01}).learn(sessions, spec)
    w_true = true_weights(spec)
    # Held-out episodes: returns under the learned reward rank like the true reward's.
    test = make_session(rng, spec, n_episodes=14)
    learned = [reward.episode_return(ep.states) for ep in test.episodes]
    truth = [float(w_true @ spec.summed(ep.states)) for ep in test.episodes]
    from scipy.stats import spearmanr

    assert spearmanr(learned, truth).statistic > 0.9
    assert reward.config["ranked_right"] >= 0.9 * reward.config["comparisons"]


def test_green_light_pairs_and_no_comparisons() -> None:
    rng = np.random.default_rng(2)
    spec = small_spec()
    s = make_session(rng, spec, n_episodes=5)
    plain = comparison_pairs(s, green_light=False)
    assert len(plain) == 4
    green = comparison_pairs(s, green_light=True)
    assert green[4:] == [(4, 0), (4, 1), (4, 2), (4, 3)]
    zero = make_session(rng, spec, n_episodes=4, preferences="zero")
    zero = replace(zero, episodes=tuple(replace(e, green_light=False) for e in zero.episodes))
    nothing = get_learner("bt").learn([zero], spec)  # no data: the prior's optimum
    assert nothing.config["comparisons"] == 0 and np.all(nothing.w == 0)
    with pytest.raises(SoaprlError, match="l2"):
        BradleyTerryConfig(l2=0.0)
