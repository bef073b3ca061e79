"""Algorithm 3 end to end with simulated teachers."""

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.store.sessions import read_session
from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
from soaprl.tasks.cartpole.features import cartpole_reward_features
from soaprl.teaching import TeachConfig, teach


def _first_run(tmp_path, seed, teacher="noisy"):
    cfg = TeachConfig(teacher=teacher, seed=seed, max_episodes=40,
                      env_options={"init_state": PAPER_INIT_STATES[0]})
    return teach(cfg, tmp_path / f"run1-{seed}.db")


def test_noisy_teacher_balances_within_40_episodes(tmp_path):
    solved = 0
    for seed in range(4):
        r = _first_run(tmp_path, seed)
        last = r.session.episodes[-1]
        solved += last.length == 5000 and last.green_light
    assert solved >= 3


def test_soap_weights_follow_eq_5(tmp_path):
    r = _first_run(tmp_path, 0)
    s = read_session(tmp_path / "run1-0.db")
    spec = cartpole_reward_features()
    w = np.zeros(spec.n_features)
    for prev, cur, w_rec in zip(s.episodes[:-1], s.episodes[1:], s.weights[1:], strict=True):
        w = w + 1.0 * (spec.summed(cur.states) - spec.summed(prev.states)) * cur.preference
        np.testing.assert_array_equal(w, w_rec)
    np.testing.assert_array_equal(r.reward.w, w)
    assert s.episodes[0].preference == 0
    assert set(e.preference for e in s.episodes[1:]) <= {-1, 0, 1}


def test_second_run_chains_w_and_starts_policy_afresh(tmp_path):
    first = _first_run(tmp_path, 1)
    first.reward.save(tmp_path / "r1.json")
    r1 = LinearReward.load(tmp_path / "r1.json", task="cartpole", spec=cartpole_reward_features())
    cfg = TeachConfig(seed=1, max_episodes=60, env_options={"init_state": PAPER_INIT_STATES[1]})
    second = teach(cfg, tmp_path / "run2.db", init_reward=r1)
    np.testing.assert_array_equal(second.session.w_init, first.reward.w)
    assert second.session.episodes[-1].length == 5000
    assert first.session.content_hash in second.reward.sessions
    # A fresh policy fails early from the second start state.
    assert second.session.episodes[0].length < 200


def test_init_policy_continues_the_taught_policy(tmp_path):
    first = _first_run(tmp_path, 2, teacher="oracle")
    cfg = TeachConfig(teacher="oracle", max_episodes=1, env_options={"init_state": PAPER_INIT_STATES[0]})
    again = teach(cfg, tmp_path / "again.db", init_policy=first.session)
    assert again.session.episodes[0].length == 5000


def test_resume_continues_the_count(tmp_path):
    cfg = TeachConfig(teacher="oracle", max_episodes=3, env_options={"init_state": PAPER_INIT_STATES[0]})
    path = tmp_path / "s.db"
    teach(cfg, path)
    with pytest.raises(SoaprlError, match="finished"):
        teach(cfg, path, resume=True)


def test_bad_init_reward_is_refused(tmp_path):
    from soaprl.features import RBFSpec

    other = LinearReward(RBFSpec.grid((0,), (-1,), (1,), (3,), state_size=4), np.zeros(3), "cartpole")
    with pytest.raises(SoaprlError, match="feature spec"):
        teach(TeachConfig(max_episodes=2), tmp_path / "x.db", init_reward=other)
    assert not (tmp_path / "x.db").exists()
