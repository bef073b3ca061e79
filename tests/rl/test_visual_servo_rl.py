"""RL on the visual-servoing task: compiled episode vs the env loop, learning, determinism, bad input."""

import numpy as np
import pytest

from soaprl.envs.visual_servo import STATE_SIZE
from soaprl.envs.visual_servo_task import (
    TEACH_ENV_OPTIONS,
    TRANSFER_ENV_OPTIONS,
    make_visual_servo_env,
    visual_servo_policy_features,
    visual_servo_reward_features,
)
from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.visual_servo import (
    VisualServoRollout,
    reference_visual_servo_episode,
    train_visual_servo_run,
)

#: Holding still on the locked arm tracks at 0.621 (docs/visual_servo.md).
HOLD_STILL_ERROR = 0.621


def _reward(rng: np.random.Generator) -> LinearReward:
    spec = visual_servo_reward_features()
    return LinearReward(spec, rng.normal(size=spec.n_features), task="visual-servo", scale=0.7)


@pytest.mark.parametrize("options", [TRANSFER_ENV_OPTIONS, TEACH_ENV_OPTIONS], ids=["transfer", "teach"])
def test_kernel_matches_env_loop(options):
    rng = np.random.default_rng(3)
    reward = _reward(rng)
    rollout = VisualServoRollout(options, reward=reward)
    # Large enough weights that the arm moves, the target leaves the frame and comes back.
    theta = rng.normal(scale=0.8, size=rollout.n_params)
    fast = rollout.run(theta, record=True)
    policy = LinearPolicy(visual_servo_policy_features(), theta.reshape(2, -1))
    slow = reference_visual_servo_episode(make_visual_servo_env(**options), policy, reward)
    assert fast.states.shape == slow.states.shape == (600, STATE_SIZE)
    np.testing.assert_allclose(fast.states, slow.states, rtol=0, atol=1e-9)
    assert fast.baseline_return == pytest.approx(slow.baseline_return, rel=1e-12)
    assert fast.learned_return == pytest.approx(slow.learned_return, rel=1e-10)
    assert np.ptp(fast.states[:, 0]) > 0.5 and not fast.states[:, 16].all()


def test_kernel_without_reward_and_zero_policy():
    rollout = VisualServoRollout()
    out = rollout.run(np.zeros(rollout.n_params))
    assert out.learned_return == 0.0 and out.states is None
    assert rollout.tracking_error(out.baseline_return) == pytest.approx(HOLD_STILL_ERROR, abs=1e-3)
    again = rollout.run(np.zeros((2, 441)))
    assert again.baseline_return == out.baseline_return


def test_rl_improves_on_the_locked_arm():
    r = train_visual_servo_run(None, TRANSFER_ENV_OPTIONS, episodes=40, seed=0)
    base = np.asarray(r["baseline_returns"])
    assert base.shape == (40,) and r["learned_returns"] is None
    assert r["returns"] == r["baseline_returns"]
    first, last = base[:10].mean(), base[-10:].mean()
    assert last > first + 0.1 * abs(first)
    # Not merely less exploration: the mean policy tracks better than holding still.
    assert r["final_tracking_error"] < HOLD_STILL_ERROR - 0.05


def test_learned_reward_run_reports_both_returns_and_is_deterministic():
    reward = _reward(np.random.default_rng(5))
    a = train_visual_servo_run(reward, episodes=12, seed=[1, 2])
    b = train_visual_servo_run(reward, episodes=12, seed=[1, 2])
    assert a["returns"] == a["learned_returns"] and a["reward"] == "soap"
    assert a["baseline_returns"] != a["returns"]
    for key in ("baseline_returns", "learned_returns", "final_baseline_return"):
        assert a[key] == b[key]
    c = train_visual_servo_run(reward, episodes=12, seed=[1, 3])
    assert c["baseline_returns"] != a["baseline_returns"]
    cem = train_visual_servo_run(None, episodes=10, seed=0, method="cem")
    assert cem["method"] == "cem" and len(cem["baseline_returns"]) == 10


def test_baseline_run_can_be_measured_by_a_learned_reward():
    reward = _reward(np.random.default_rng(6))
    r = train_visual_servo_run(None, episodes=5, seed=0, measure=reward)
    plain = train_visual_servo_run(None, episodes=5, seed=0)
    assert r["baseline_returns"] == plain["baseline_returns"]
    assert len(r["learned_returns"]) == 5 and r["reward"] == "baseline"


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg and msg
    return msg


@pytest.mark.parametrize(
    ("options", "words"),
    [
        ({"active_joints": (2, 9)}, "active_joints"),
        ({"active_joints": (0, 3), "locked_joints": (0, 3)}, "no active joint"),
        ({"locked_joints": tuple(range(7)), "active_joints": None}, "no active joint"),
        ({"init_q_noise": 0.1}, "init_q_noise"),
        ({"camera_rpy_deg": (0.0, 180.0, 0.0)}, "cannot see the screen"),
    ],
)
def test_bad_env_options_are_one_line_errors(options, words):
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, options, episodes=2, seed=0)
    assert words in _one_line(exc)


def test_bad_arguments_are_one_line_errors():
    rollout = VisualServoRollout()
    with pytest.raises(SoaprlError) as exc:
        rollout.run(np.zeros(10))
    assert "882" in _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, episodes=0)
    _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, episodes=2, method="sgd")
    _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, episodes=2, seed=-1)
    _one_line(exc)
    other = LinearReward(visual_servo_reward_features(), np.zeros(25), task="cartpole")
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(other, episodes=2)
    assert "cartpole" in _one_line(exc)
    wide = RBFSpec.grid((0,), (-1.0,), (1.0,), (3,), state_size=20)
    with pytest.raises(SoaprlError) as exc:
        VisualServoRollout(reward=LinearReward(wide, np.zeros(3), task="visual-servo"))
    _one_line(exc)
