"""The generic gymnasium rollout: deterministic, the same episode as the teaching env, scaled actions."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.gym_rollout import GymRollout
from soaprl.rl.rollout import Rollout
from soaprl.task import get_task

REPO = Path(__file__).resolve().parents[2]
PENDULUM = REPO / "examples" / "pendulum" / "pendulum.toml"
MOUNTAIN_CAR = REPO / "examples" / "mountain_car" / "mountain_car.toml"


def _reward(task, seed=0) -> LinearReward:  # noqa: ANN001
    spec = task.reward_features()
    w = np.random.default_rng(seed).normal(size=spec.n_features)
    return LinearReward(spec, w, task.name, scale=0.5, task_hash=task.source_hash)


def _by_hand(task, theta, n):  # noqa: ANN001, ANN202
    """The teaching loop's view: the task's env stepped with LinearPolicy, n steps."""
    env = task.make_env(**task.default_env_options)
    policy = LinearPolicy(task.policy_features(), theta.reshape(task.action_dim, -1))
    obs, _ = env.reset()
    states, env_return = [], 0.0
    for _ in range(n):
        states.append(obs)
        obs, r, terminated, truncated, _ = env.step(policy.predict(obs))
        env_return += r
        if terminated or truncated:
            break
    return np.array(states), env_return


def test_is_a_rollout_and_episodes_are_functions_of_theta():
    task = get_task(PENDULUM)
    rollout = GymRollout(task, reward=_reward(task))
    assert isinstance(rollout, Rollout)
    assert rollout.n_params == task.policy_features().n_features and rollout.max_steps == 200
    theta = np.random.default_rng(1).normal(size=rollout.n_params)
    a, b = rollout.run(theta, record=True), rollout.run(theta, record=True)
    assert (a.ret, a.env_return, a.steps) == (b.ret, b.env_return, b.steps)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.states.shape == (200, 2) and a.steps == 200 and not a.terminated
    np.testing.assert_allclose(a.states[0], [np.pi, 0.0], atol=1e-6)  # the hanging start


def test_the_same_episode_as_the_teaching_env_and_the_learned_return():
    task = get_task(PENDULUM)
    reward = _reward(task)
    rollout = GymRollout(task, reward=reward)
    theta = np.random.default_rng(2).normal(size=rollout.n_params)
    out = rollout.run(theta, record=True)
    # The kernel's r(s) is w . phi(s) of the recorded states (periodic theta included).
    assert out.ret == pytest.approx(reward.episode_return(out.states), rel=1e-10, abs=1e-9)
    # Sums are ordered differently from numpy's, so the two agree to round-off at first.
    states, _ = _by_hand(task, theta, 50)
    np.testing.assert_allclose(out.states[:50], states, rtol=1e-6, atol=1e-6)
    baseline = GymRollout(task).run(theta)
    assert baseline.ret == baseline.env_return == pytest.approx(out.env_return)


def test_actions_are_scaled_onto_the_box_bounds():
    task = get_task(PENDULUM)
    rollout = GymRollout(task)
    n = task.policy_features().n_features
    for weight, torque in ((5.0, 2.0), (0.25, 0.5), (-5.0, -2.0)):
        rollout.run(np.full(n, weight))  # normalized features: theta . f = weight
        assert rollout.env.env.unwrapped.last_u == pytest.approx(torque)


def test_failure_test_and_env_termination():
    task = get_task(MOUNTAIN_CAR)
    rollout = GymRollout(task)
    idle = rollout.run(np.zeros(rollout.n_params))
    assert idle.steps == 999 and idle.terminated  # missed the flag: a failure for restarts
    # Push along the velocity: a policy of sign(velocity) over the velocity grid reaches it.
    spec = task.policy_features()
    signs = np.sign(np.asarray(spec.centers[1]))
    theta = np.tile(np.where(signs == 0, -1.0, signs), spec.counts[0]) * 5.0
    out = rollout.run(theta)
    assert out.steps < 300 and not out.terminated and out.env_return > 80


def test_scenarios_and_a_shorter_cap():
    task = get_task(PENDULUM)
    push = GymRollout(task, task.scenario("push").env_options, max_steps=20)
    out = push.run(np.zeros(push.n_params), record=True)
    assert out.steps == 20
    np.testing.assert_allclose(out.states[0], [np.pi, 2.0], atol=1e-6)


def test_a_task_without_a_task_file_steps_its_own_env():
    cart = get_task("cartpole")
    generic = GymRollout(replace(cart, make_rollout=None), {"max_steps": 300})
    compiled = cart.make_rollout(dict(cart.default_env_options), max_steps=300)
    for theta in (np.zeros(generic.n_params), np.random.default_rng(3).normal(0, 0.5, generic.n_params)):
        a, b = generic.run(theta), compiled.run(theta)
        assert a.steps == b.steps and a.terminated == b.terminated


def test_bad_input():
    task = get_task(PENDULUM)
    rollout = GymRollout(task)
    with pytest.raises(SoaprlError, match="weights"):
        rollout.run(np.zeros(3))
    with pytest.raises(SoaprlError, match="not 'pendulum'"):
        GymRollout(task, reward=_reward(get_task(MOUNTAIN_CAR)))


def test_rl_restarts_follow_the_task_files_failure_test():
    from soaprl.rl.training import TrainConfig, run_training

    # 50 steps never reach the flag: every rollout fails, the search stalls and restarts.
    config = TrainConfig(task=str(MOUNTAIN_CAR), episodes=40, eval_every=20, max_steps=50,
                         restart_patience=10)
    assert run_training(config, 0).restarts >= 1
    # The pendulum declares no failure test and never terminates: no restarts.
    config = TrainConfig(task=str(PENDULUM), episodes=40, eval_every=20, max_steps=50,
                         restart_patience=10)
    assert run_training(config, 0).restarts == 0
