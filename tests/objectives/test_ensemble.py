"""Bootstrap ensembles of SOAP and Bradley-Terry rewards: reproducible, centred on the reward,
stored in its JSON (rewards without one keep their identity), refused where nothing resamples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.ensemble import add_ensemble, check_ensemble
from soaprl.objectives.learners import get_learner
from soaprl.objectives.reward import LinearReward

from .synth import make_session, small_spec


def _learned(method: str, seed: int = 0, members: int = 16, ens_seed: int = 0):  # noqa: ANN202
    rng = np.random.default_rng(seed)
    spec = small_spec()
    sessions = [make_session(rng, spec, n_episodes=12)]
    learner = get_learner(method, {"absorbing": False})
    reward = learner.learn(sessions, spec)
    return reward, add_ensemble(learner, reward, sessions, spec, members, ens_seed)


@pytest.mark.parametrize("method", ["soap", "bt"])
def test_one_seed_one_ensemble_and_members_that_differ(method):
    reward, a = _learned(method)
    _, b = _learned(method)
    _, c = _learned(method, ens_seed=1)
    assert a.ensemble.shape == (16, reward.spec.n_features)
    np.testing.assert_array_equal(a.ensemble, b.ensemble)
    assert not np.array_equal(a.ensemble, c.ensemble)
    assert len({tuple(row) for row in a.ensemble}) > 8  # resampled, not copies
    np.testing.assert_array_equal(a.w, reward.w)  # the reward itself is unchanged
    assert a.config["ensemble"] == {"members": 16, "seed": 0, "resampled":
                                    "comparisons, with replacement (the bootstrap)"}


def test_soap_members_average_to_the_reward():
    # Each comparison is drawn once on average, so the members' mean is the reward's weights.
    reward, big = _learned("soap", members=1000)
    spread = np.abs(big.ensemble - reward.w).max()
    assert np.abs(big.ensemble.mean(axis=0) - reward.w).max() < 0.1 * spread


def test_bt_members_rank_the_teachers_episodes_mostly_as_the_reward_does():
    reward, ens = _learned("bt")
    session = make_session(np.random.default_rng(0), small_spec(), n_episodes=12)
    phis = np.stack([reward.spec.summed(e.states) for e in session.episodes])
    from scipy.stats import spearmanr

    agree = [spearmanr(phis @ m, phis @ reward.w).statistic for m in ens.ensemble]
    assert np.median(agree) > 0.5


def test_the_ensemble_rides_in_the_json_and_old_rewards_keep_their_identity(tmp_path):
    reward, ens = _learned("soap")
    assert "ensemble" not in reward.to_dict()
    assert ens.identity_hash() != reward.identity_hash()
    back = LinearReward.load(ens.save(tmp_path / "r.json"))
    np.testing.assert_array_equal(back.ensemble, ens.ensemble)
    assert back.identity_hash() == ens.identity_hash()
    body = json.loads((tmp_path / "r.json").read_text())
    for bad, words in ((["x"], "list of lists"), ([[1.0, 2.0]], r"ensemble must be \(members"),
                       ([[1.0] * 25, [1.0] * 24], "differ in length"),
                       ([[1e300] * 25, [0.0] * 25], "too large")):
        (tmp_path / "bad.json").write_text(json.dumps({**body, "ensemble": bad}))
        with pytest.raises(SoaprlError, match=words) as err:
            LinearReward.load(tmp_path / "bad.json")
        assert "\n" not in str(err.value)


def test_member_step_weights_follow_the_absorbing_end():
    rng = np.random.default_rng(2)
    spec = small_spec()
    sessions = [make_session(rng, spec, n_episodes=10)]
    learner = get_learner("bt", {"absorbing": True})
    reward = add_ensemble(learner, learner.learn(sessions, spec), sessions, spec, 4, 3)
    assert reward.absorbing and reward.ensemble.shape == (4, spec.n_features + 1)
    weights, offsets = reward.member_step_weights(50)
    for k in range(4):
        member = LinearReward(spec=spec, w=reward.ensemble[k, :-1], w_abs=reward.ensemble[k, -1],
                              horizon=reward.horizon, task=reward.task, scale=reward.scale)
        w, c = member.step_weights(50)
        np.testing.assert_allclose(weights[k], w, rtol=1e-14)
        assert offsets[k] == pytest.approx(c, rel=1e-14)
    with pytest.raises(SoaprlError, match="no ensemble"):
        learner.learn(sessions, spec).member_step_weights()


@pytest.mark.parametrize("method, members, words", [
    ("reirl", 8, "not comparisons"), ("perceptron", 8, "not comparisons"),
    ("soap", 1, "at least 2"), ("bt", 10**6, "more than soaprl allows"),
])
def test_what_cannot_be_an_ensemble_is_refused_in_one_line(method, members, words):
    with pytest.raises(SoaprlError, match=words) as err:
        check_ensemble(method, members)
    assert "\n" not in str(err.value)
