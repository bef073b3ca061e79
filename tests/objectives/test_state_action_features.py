"""Reward features that read the action: [s, a] inputs for SOAP (online and batch), BT,
REIRL and the perceptron, and the generic rollout's compiled reward equal to the Python one."""

from __future__ import annotations

import numpy as np
import pytest

import soaprl
from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, features_input
from soaprl.objectives.learners import get_learner
from soaprl.rl.gym_rollout import GymRollout
from soaprl.task import get_task
from tests.test_taskfile import BASE, _write

EFFORT = BASE + '''
[reward_features]
dims = [0, 1]
lows = [-1.0, -1.0]
highs = [1.0, 1.0]
counts = [3, 3]
action_counts = [5]
additive = true
'''


def test_a_spec_reads_state_then_action():
    spec = RBFSpec.grid([0, 1], [-1.0, -1.0], [1.0, 1.0], [3, 5], 1, action_size=1, additive=True)
    assert spec.input_size == 2 and RBFSpec.from_json(spec.to_json()).same_as(spec)
    x = features_input(spec, np.zeros((4, 1)), np.linspace(-1, 1, 4)[:, None])
    assert x.shape == (4, 2) and x[-1, 1] == 1.0
    with pytest.raises(SoaprlError, match="actions"):
        features_input(spec, np.zeros((4, 1)))
    assert "action_size" not in RBFSpec.grid([0], [0.0], [1.0], [3], 1).to_dict()


def test_every_learner_and_the_rollout_price_the_action(tmp_path):
    path = str(_write(tmp_path, EFFORT))
    task = get_task(path)
    spec = task.reward_features()
    assert spec.action_size == 1 and spec.n_features == 3 + 3 + 5
    taught = soaprl.teach(path, teacher="oracle", session=tmp_path / "s.db", max_episodes=4)
    session = taught.session
    # The online SOAP reward is over [s, a]: its weights moved on the action's block too.
    assert taught.reward.spec.same_as(spec) and np.any(taught.reward.w[6:] != 0)
    for name in ("soap", "bt", "reirl", "perceptron"):
        reward = get_learner(name).learn([session], spec)
        assert reward.spec.same_as(spec) and reward.w.shape == (spec.n_features,)
        ep = session.episodes[-1]
        assert np.isfinite(reward.episode_return(ep.states, actions=ep.actions))
    # The compiled rollout's learned return equals the Python reward of its own [s, a] rows.
    reward = taught.reward
    rollout = GymRollout(task, reward=reward)
    theta = np.random.default_rng(3).normal(size=rollout.n_params)
    out = rollout.run(theta, record=True)
    policy = soaprl.LinearPolicy(task.policy_features(), theta[None, :])
    actions = np.array([policy.predict(s) for s in out.states])
    expected = reward.episode_return(out.states, actions=actions)
    assert out.ret == pytest.approx(expected, rel=1e-6, abs=1e-6)
