"""SOAP: the batch recomputation of eq. 5 equals the online weights bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.learners import get_learner
from soaprl.objectives.soap import soap_update, soap_weights

from .synth import make_session, small_spec


def test_soap_update_is_eq5() -> None:
    rng = np.random.default_rng(0)
    w, a, b = rng.normal(size=(3, 7))
    for p in (-1, 0, 1):
        np.testing.assert_array_equal(soap_update(w, a, b, p, 0.3), w + 0.3 * (b - a) * p)
    assert soap_update(w, a, b, 1, 0.3) is not w


def test_batch_equals_online_synthetic_chain() -> None:
    rng = np.random.default_rng(1)
    spec = small_spec()
    first = make_session(rng, spec, n_episodes=9, alpha=0.7)
    second = make_session(rng, spec, n_episodes=6, alpha=0.7, w_init=first.weights[-1],
                          start=(0.9, -0.9))
    for s in (first, second):
        trace = soap_weights(s, spec, s.w_init)
        assert len(trace) == len(s.weights)
        for batch, online in zip(trace, s.weights, strict=True):
            np.testing.assert_array_equal(batch, online)
    reward = get_learner("soap").learn([first, second], spec)
    np.testing.assert_array_equal(reward.w, second.weights[-1])
    assert all(r["chained"] and r["matches_online"] for r in reward.config["sessions"])
    assert reward.sessions == [first.content_hash, second.content_hash]


def test_independent_sessions_add_their_updates() -> None:
    rng = np.random.default_rng(2)
    spec = small_spec()
    a = make_session(rng, spec, n_episodes=5)
    b = make_session(rng, spec, n_episodes=5)  # also taught from zero, not chained
    reward = get_learner("soap").learn([a, b], spec)
    expected = a.weights[-1] + (b.weights[-1] - b.w_init)
    np.testing.assert_allclose(reward.w, expected, rtol=1e-12, atol=1e-12)
    report = reward.config["sessions"]
    assert report[0]["chained"] and not report[1]["chained"]


def test_batch_equals_online_teaching_loop(tmp_path) -> None:
    teaching = pytest.importorskip("soaprl.teaching")
    from soaprl.task import get_task

    spec = get_task("cartpole").reward_features()
    cfg = teaching.TeachConfig(seed=3, max_episodes=4)
    first = teaching.teach(cfg, tmp_path / "run1.db")
    cfg2 = teaching.TeachConfig(seed=4, max_episodes=3,
                                env_options={"init_state": [0.0, 0.0, 0.0, -0.6]})
    second = teaching.teach(cfg2, tmp_path / "run2.db", init_reward=first.reward)
    reward = get_learner("soap").learn([first.session, second.session], spec)
    np.testing.assert_array_equal(reward.w, second.session.weights[-1])
    np.testing.assert_array_equal(reward.w, second.reward.w)
    assert all(r["matches_online"] for r in reward.config["sessions"])


def test_bounded_update_moves_by_alpha_whatever_the_lengths() -> None:
    from soaprl.objectives.soap import SoapConfig, green_light_update

    rng = np.random.default_rng(5)
    w, a, b = rng.normal(size=(3, 7))
    step = soap_update(w, 10 * a, 1000 * b, -1, 0.3, "bounded") - w
    assert np.abs(step).sum() == pytest.approx(0.3)
    np.testing.assert_allclose(step, -0.3 * (1000 * b - 10 * a) / np.abs(1000 * b - 10 * a).sum())
    np.testing.assert_array_equal(soap_update(w, a, a, 1, 0.3, "bounded"), w)
    # The green light's pair (final, previous) undoes a mistaken last paper step exactly.
    mistaken = soap_update(w, a, b, -1, 1.0)
    np.testing.assert_allclose(green_light_update(mistaken, [a], b, 1.0), w, rtol=1e-12, atol=1e-12)
    with pytest.raises(SoaprlError, match="unknown SOAP update"):
        SoapConfig(update="clipped")


def test_batch_follows_the_session_settings_by_default() -> None:
    from dataclasses import replace

    rng = np.random.default_rng(6)
    spec = small_spec()
    s = make_session(rng, spec, n_episodes=6)
    taught = replace(s, config={**s.config, "soap_update": "bounded", "soap_green_light": True})
    as_taught = get_learner("soap").learn([taught], spec)
    explicit = get_learner("soap", {"update": "bounded", "green_light": True}).learn([s], spec)
    np.testing.assert_array_equal(as_taught.w, explicit.w)
    assert as_taught.config["update"] == "bounded" and as_taught.config["green_light"]
    paper = get_learner("soap", {"update": "paper"}).learn([taught], spec)
    assert paper.config["update"] == "paper"


def test_online_absorbing_bounded_green_light_session_equals_batch(tmp_path) -> None:
    from soaprl.task import get_task
    from soaprl.teaching import TeachConfig, teach

    spec = get_task("cartpole").reward_features()
    cfg = TeachConfig(seed=0, max_episodes=40, absorbing=True, soap_update="bounded",
                      soap_green_light=True)
    result = teach(cfg, tmp_path / "s.db")
    s = result.session
    assert result.solved
    assert s.config["absorbing"] is True and s.config["horizon"] == 5000
    assert s.config["soap_update"] == "bounded" and s.config["soap_green_light"] is True
    assert s.config["approved_episode"] == s.episodes[-1].index
    assert all(w.shape == (spec.n_features + 1,) for w in s.weights)
    batch = get_learner("soap").learn([s], spec)  # as taught: the session's own settings
    assert batch.absorbing and batch.horizon == 5000
    np.testing.assert_array_equal(batch.w, s.weights[-1][:-1])
    assert batch.w_abs == s.weights[-1][-1] == result.reward.w_abs
    np.testing.assert_array_equal(result.reward.w, batch.w)
    assert batch.config["sessions"][0]["matches_online"]
    # Going on pays more than the absorbing state, where the taught episodes went.
    assert batch.w_abs < float(np.mean(batch.batch(s.episodes[-1].states)))
