"""RL on the visual-servoing task: compiled episode vs the env loop, learning, determinism, bad input."""

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.tasks.visual_servo.env import S_Q, STATE_SIZE
from soaprl.tasks.visual_servo.rollout import (
    VS_POLICIES,
    VisualServoRollout,
    policy_features,
    policy_parameterization,
    reference_visual_servo_episode,
    train_visual_servo_run,
)
from soaprl.tasks.visual_servo.task import (
    TEACH_ENV_OPTIONS,
    TRANSFER_ENV_OPTIONS,
    make_visual_servo_env,
    visual_servo_policy_features,
    visual_servo_reward_features,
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


@pytest.mark.parametrize("name", ["p", "pd"])
def test_gain_policies_match_the_env_loop(name):
    # The gain policies are linear RBF policies with tied weights: the same kernel, the same twin.
    rng = np.random.default_rng(4)
    reward = _reward(rng)
    param = policy_parameterization(name)
    rollout = VisualServoRollout(policy_spec=param.spec, reward=reward)
    # A tracking controller (A3 against x, A6 with y) with every gain perturbed. An unstable loop
    # would amplify the kernels' last-bit differences (summation order) exponentially.
    n_dims = param.n_params // 2
    gains = np.zeros((2, n_dims))
    gains[0, 0], gains[1, 1] = -5.0, 4.0
    gains = gains.reshape(-1) + rng.normal(scale=0.5, size=param.n_params)
    fast = rollout.run(param.weights(gains), record=True)
    slow = reference_visual_servo_episode(make_visual_servo_env(**TRANSFER_ENV_OPTIONS), param.policy(gains),
                                          reward)
    np.testing.assert_allclose(fast.states, slow.states, rtol=0, atol=1e-9)
    assert fast.baseline_return == pytest.approx(slow.baseline_return, rel=1e-12)
    assert fast.learned_return == pytest.approx(slow.learned_return, rel=1e-10)
    assert np.ptp(fast.states[:, 0]) > 0.05 and np.ptp(fast.states[:, S_Q + 2]) > 0.1  # A3 turns (rad)


@pytest.mark.parametrize("name", ["p", "pd"])
def test_gain_policy_is_clipped_gains_on_tanh_of_the_observation(name):
    rng = np.random.default_rng(7)
    param = policy_parameterization(name)
    n_dims = 2 if name == "p" else 4
    assert param.n_params == 2 * n_dims and param.spec.n_features == 2**n_dims
    for _ in range(20):
        gains = rng.normal(scale=2.0, size=param.n_params)
        obs = rng.uniform(-1.0, 1.0, size=4)
        expected = np.clip(gains.reshape(2, n_dims) @ np.tanh(obs[:n_dims]), -1.0, 1.0)
        np.testing.assert_allclose(param.policy(gains).predict(obs), expected, rtol=0, atol=1e-12)
    # No constant term: a centred, still target gives no motion whatever the gains.
    np.testing.assert_allclose(param.policy(rng.normal(size=param.n_params)).predict(np.zeros(4)), 0.0,
                               atol=1e-15)
    assert policy_parameterization("grid").basis is None and policy_parameterization("grid").n_params == 882


def test_kernel_without_reward_and_zero_policy():
    rollout = VisualServoRollout()
    out = rollout.run(np.zeros(rollout.n_params))
    assert out.learned_return == 0.0 and out.states is None
    assert rollout.tracking_error(out.baseline_return) == pytest.approx(HOLD_STILL_ERROR, abs=1e-3)
    again = rollout.run(np.zeros((2, 441)))
    assert again.baseline_return == out.baseline_return


@pytest.mark.parametrize("policy", VS_POLICIES)
def test_rl_improves_on_the_locked_arm(policy):
    r = train_visual_servo_run(None, TRANSFER_ENV_OPTIONS, episodes=40, seed=0, policy=policy)
    base = np.asarray(r["baseline_returns"])
    assert base.shape == (40,) and r["learned_returns"] is None
    assert r["returns"] == r["baseline_returns"] and r["policy"] == policy
    assert len(r["final_params"]) == r["n_params"] == policy_parameterization(policy).n_params
    first, last = base[:10].mean(), base[-10:].mean()
    assert last > first + 0.1 * abs(first)
    # Not merely less exploration: the mean policy tracks better than holding still.
    assert r["final_tracking_error"] < HOLD_STILL_ERROR - 0.05


def test_proportional_gains_track_like_the_reference_within_100_episodes():
    # docs/visual_servo.md: the reproduction's setting; every baseline run ends near 0.006.
    r = train_visual_servo_run(None, episodes=100, seed=[0, 3], policy="p")
    assert r["roll_out_start"] and r["final_tracking_error"] < 0.042  # the reference IBVS's error
    gains = np.asarray(r["final_params"]).reshape(2, 2)
    assert gains[0, 0] < 0 < gains[1, 1]  # A3 pans against x, A6 tilts with y (J = diag(1.34, -1.99))


def test_rolled_out_start_is_the_first_episode():
    anchored = train_visual_servo_run(None, episodes=3, seed=1, policy="p")
    rollout = VisualServoRollout()
    assert anchored["baseline_returns"][0] == rollout.run(np.zeros(rollout.n_params)).baseline_return
    plain = train_visual_servo_run(None, episodes=3, seed=1, policy="p", roll_out_start=False)
    assert not plain["roll_out_start"] and plain["baseline_returns"][0] != anchored["baseline_returns"][0]
    grid = train_visual_servo_run(None, episodes=2, seed=1)
    assert grid["policy"] == "grid" and not grid["roll_out_start"]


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
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, episodes=2, policy="rbf3")
    assert "grid, p, pd" in _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(None, episodes=2, policy="p", theta0=np.zeros(882))
    assert "4" in _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        policy_parameterization("p").weights(np.zeros(3))
    _one_line(exc)
    with pytest.raises(SoaprlError) as exc:
        policy_features("pid")
    _one_line(exc)
    other = LinearReward(visual_servo_reward_features(), np.zeros(25), task="cartpole")
    with pytest.raises(SoaprlError) as exc:
        train_visual_servo_run(other, episodes=2)
    assert "cartpole" in _one_line(exc)
    wide = RBFSpec.grid((0,), (-1.0,), (1.0,), (3,), state_size=20)
    with pytest.raises(SoaprlError) as exc:
        VisualServoRollout(reward=LinearReward(wide, np.zeros(3), task="visual-servo"))
    _one_line(exc)
