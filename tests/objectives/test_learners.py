"""The learner seam: registry, provenance, save/load, and one-line refusals of bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.jsonio import read_artifact
from soaprl.objectives.learners import ObjectiveLearner, get_learner, learner_names
from soaprl.objectives.reward import REWARD_FORMAT, REWARD_KIND, LinearReward

from .synth import make_session, small_spec

METHODS = ("soap", "reirl", "reirlp", "perceptron", "bt")


def one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg
    return msg


def test_registry_has_the_five_methods() -> None:
    assert set(learner_names()) == set(METHODS)
    for name in METHODS:
        learner = get_learner(name)
        assert isinstance(learner, ObjectiveLearner) and learner.name == name


def test_unknown_method_lists_the_choices() -> None:
    with pytest.raises(SoaprlError) as exc:
        get_learner("maxent")
    msg = one_line(exc)
    assert all(m in msg for m in METHODS)


@pytest.mark.parametrize("method", METHODS)
def test_reward_records_provenance_and_round_trips(method: str, tmp_path) -> None:
    spec = small_spec()
    rng = np.random.default_rng(0)
    sessions = [make_session(rng, spec, n_episodes=6), make_session(rng, spec, n_episodes=5)]
    reward = get_learner(method).learn(sessions, spec)
    assert reward.method == method and reward.task == "synthetic"
    assert reward.sessions == [s.content_hash for s in sessions]
    assert reward.config and np.all(np.isfinite(reward.w))
    path = reward.save(tmp_path / f"{method}.json")
    header = read_artifact(path, REWARD_KIND, REWARD_FORMAT)
    assert header["soaprl_version"]
    back = LinearReward.load(path)
    np.testing.assert_array_equal(back.w, reward.w)
    assert back.scale == reward.scale and back.config == reward.config
    assert back.spec.same_as(spec)


@pytest.mark.parametrize("method", METHODS)
def test_bad_input_is_refused_in_one_line(method: str) -> None:
    spec = small_spec()
    rng = np.random.default_rng(1)
    good = make_session(rng, spec, n_episodes=4)
    learner = get_learner(method)

    with pytest.raises(SoaprlError) as exc:
        learner.learn([], spec)
    assert "at least one session" in one_line(exc)

    single = replace(good, episodes=good.episodes[:1], weights=good.weights[:1])
    with pytest.raises(SoaprlError) as exc:
        learner.learn([single], spec)
    assert "at least two" in one_line(exc)

    other = replace(good, task="visual-servo", path="b.db")
    with pytest.raises(SoaprlError) as exc:
        learner.learn([replace(good, path="a.db"), other], spec)
    msg = one_line(exc)
    assert "different tasks" in msg and "a.db" in msg and "b.db" in msg

    states = good.episodes[2].states.copy()
    states[3, 1] = np.nan
    broken = replace(good, episodes=(*good.episodes[:2], replace(good.episodes[2], states=states),
                                     *good.episodes[3:]))
    with pytest.raises(SoaprlError) as exc:
        learner.learn([broken], spec)
    assert "NaN" in one_line(exc) and "episode 2" in str(exc.value)

    wrong_size = replace(good, episodes=tuple(
        replace(ep, states=np.zeros((ep.length, 3))) for ep in good.episodes))
    with pytest.raises(SoaprlError) as exc:
        learner.learn([wrong_size], spec)
    one_line(exc)


def test_soap_refuses_a_w_init_of_another_size() -> None:
    spec = small_spec()
    s = make_session(np.random.default_rng(2), spec, n_episodes=3)
    with pytest.raises(SoaprlError) as exc:
        get_learner("soap").learn([replace(s, w_init=np.zeros(3))], spec)
    assert "w_init" in one_line(exc)
