"""The preference perceptron (Algorithm 1) on episode pairs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from soaprl.objectives.learners import get_learner, trajectory_features
from soaprl.objectives.perceptron import PerceptronConfig

from .synth import make_session, small_spec


def test_first_round_moves_by_the_feature_difference() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(0), spec, n_episodes=2)
    f = trajectory_features([s], spec).features[0]
    reward = get_learner("perceptron").learn([s], spec)
    better, worse = (f[1], f[0]) if s.episodes[1].preference > 0 else (f[0], f[1])
    np.testing.assert_allclose(reward.w, better - worse)  # w_1 = 0 ties: counted a mistake
    assert reward.config["updates"] == 1


def test_no_preferences_no_update() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(1), spec, preferences="zero")
    reward = get_learner("perceptron").learn([s], spec)
    assert not np.any(reward.w) and reward.config["rounds"] == 0


def test_enough_passes_order_every_labelled_pair() -> None:
    spec = small_spec()
    rng = np.random.default_rng(2)
    sessions = [make_session(rng, spec), make_session(rng, spec)]
    learner = get_learner("perceptron", PerceptronConfig(epochs=200))
    reward = learner.learn(sessions, spec)
    for s in sessions:
        for prev, ep in zip(s.episodes, s.episodes[1:], strict=False):
            diff = reward.episode_return(ep.states) - reward.episode_return(prev.states)
            assert diff * ep.preference > 0


def test_update_only_on_mistakes() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(3), spec, n_episodes=3)
    # The same comparison twice: the second is already ranked right, so no second update.
    eps = (s.episodes[0], s.episodes[1], replace(s.episodes[0], index=2,
                                                 preference=-s.episodes[1].preference))
    twice = replace(s, episodes=eps)
    reward = get_learner("perceptron").learn([twice], spec)
    assert reward.config["rounds"] == 2 and reward.config["updates"] == 1
