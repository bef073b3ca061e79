"""The IBVS reference teacher: image Jacobian, tracking on both joint pairs, teacher behaviour."""

import gymnasium as gym
import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.task import get_task
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
from soaprl.tasks.visual_servo.env import (
    S_Q,
    S_TU,
    S_TV,
    STATE_SIZE,
    TEACH_JOINTS,
    TRANSFER_JOINTS,
    VisualServoEnv,
    target_in_camera,
    visual_servo_reset,
)
from soaprl.tasks.visual_servo.task import (
    TRANSFER_ENV_OPTIONS,
    episode_extras,
)
from soaprl.tasks.visual_servo.teacher import (
    IBVSController,
    image_jacobian,
    make_visual_servo_teacher,
    mean_tracking_error,
    reference_tracking_error,
    rollout_states,
    target_image_velocity,
)
from soaprl.teachers.base import TeacherNoise, preset
from soaprl.trajectory import Episode

#: Measured reference errors are ~0.042 on both pairs; doing nothing gives ~0.62.
TRACKING_BOUND = 0.06
ZERO_POLICY_ERROR = 0.6


def _project(state: np.ndarray, params: np.ndarray) -> np.ndarray:
    p = np.empty(3)
    target_in_camera(state[S_Q : S_Q + 7].copy(), state[S_TU], state[S_TV], params, p)
    return np.array([p[0] / (p[2] * params[31]), p[1] / (p[2] * params[32])])


def _episode(states: np.ndarray, index: int = 0) -> Episode:
    obs = states[:, :4]
    ret = float(-100.0 * np.hypot(obs[:, 0], obs[:, 1]).sum())
    return Episode(index, obs, np.zeros((len(obs), 2)), np.zeros((len(obs), 2), np.int8),
                   ret, False)


def test_mean_tracking_error():
    assert mean_tracking_error(np.array([[0.3, 0.4, 9.0, 9.0], [0.0, 0.0, 1.0, 1.0]])) == 0.25
    assert mean_tracking_error(np.zeros((0, 4))) == 0.0
    full = np.zeros((3, STATE_SIZE))
    full[:, 1] = -0.5
    assert mean_tracking_error(full) == 0.5
    with pytest.raises(SoaprlError, match="shape"):
        mean_tracking_error(np.zeros(4))


def test_image_jacobian_matches_finite_differences():
    env = VisualServoEnv()
    rng = np.random.default_rng(0)
    eps = 1e-6
    for _ in range(10):
        state = np.zeros(STATE_SIZE)
        q0 = env.home_q + rng.uniform(-0.2, 0.2, size=7)
        visual_servo_reset(q0, env.param_array, env.path, state)
        state[S_TU], state[S_TV] = rng.uniform(-0.3, 0.3, size=2)
        jac = image_jacobian(state, env.param_array, range(7))
        for j in range(7):
            plus, minus = state.copy(), state.copy()
            plus[S_Q + j] += eps
            minus[S_Q + j] -= eps
            fd = (_project(plus, env.param_array) - _project(minus, env.param_array)) / (2 * eps)
            np.testing.assert_allclose(jac[:, j], fd, atol=1e-6)
        # the target's own motion, camera still
        state[12 + 2], state[12 + 3] = rng.uniform(-0.2, 0.2, size=2)
        later = state.copy()
        later[S_TU] += eps * state[14]
        later[S_TV] += eps * state[15]
        fd = (_project(later, env.param_array) - _project(state, env.param_array)) / eps
        np.testing.assert_allclose(target_image_velocity(state, env.param_array), fd, atol=1e-5)


@pytest.mark.parametrize("joints", [TEACH_JOINTS, TRANSFER_JOINTS])
def test_reference_tracks_on_both_joint_pairs(joints):
    env = VisualServoEnv(active_joints=joints)
    error = reference_tracking_error(env)
    zero = mean_tracking_error(rollout_states(env, lambda s: np.zeros(2)))
    assert error < TRACKING_BOUND
    assert zero > ZERO_POLICY_ERROR
    # feedforward of the target's velocity removes nearly all of the lag
    assert reference_tracking_error(env, feedforward=True) < 0.1 * error


def test_reference_cannot_track_with_two_tilt_joints():
    # A2 and A4 both tilt: nothing pans, so horizontal motion is lost; the check that
    # the pair choice matters
    assert reference_tracking_error(VisualServoEnv(active_joints=(1, 3))) > 0.5


def test_controller_output_is_clipped_and_needs_the_full_state():
    env = VisualServoEnv()
    ctrl = IBVSController(env.param_array, env.active_joints)
    state = env.initial_state()
    np.testing.assert_allclose(ctrl(state), 0.0, atol=1e-12)
    state[0], state[1] = 0.9, -0.9
    a = ctrl(state)
    assert a.shape == (2,) and np.all(np.abs(a) <= 1.0) and np.abs(a).max() == 1.0
    with pytest.raises(SoaprlError, match="full simulator state"):
        ctrl(state[:4])
    with pytest.raises(SoaprlError, match="gain"):
        IBVSController(env.param_array, (0, 3), gain=0.0)


def test_teacher_corrects_toward_the_reference():
    env = VisualServoEnv()
    noise = TeacherNoise(feedback_p0=1.0, feedback_decay=0.0, flip_prob=0.0)
    teacher = make_visual_servo_teacher(noise, np.random.default_rng(0), env)
    _, info = env.reset()
    state = info["state"]
    state[0], state[1] = 0.3, 0.2
    a_ref = teacher.controller(state)
    np.testing.assert_array_equal(teacher.correction(state, a_ref), [0, 0])
    h = teacher.correction(state, a_ref - 0.5)
    np.testing.assert_array_equal(h, [1, 1])
    h = teacher.correction(state, a_ref + np.array([0.5, -0.5]))
    np.testing.assert_array_equal(h, [-1, 1])


def test_teacher_satisfaction_and_preferences():
    env = VisualServoEnv()
    teacher = make_visual_servo_teacher(preset("oracle", dt=1 / 30), np.random.default_rng(1),
                                        env)
    assert teacher.reference_error < TRACKING_BOUND
    assert teacher.tracking_threshold == pytest.approx(1.5 * teacher.reference_error)
    ctrl = IBVSController(env.param_array, env.active_joints)
    good = _episode(rollout_states(env, ctrl), 1)
    bad = _episode(rollout_states(env, lambda s: np.zeros(2)), 0)
    assert teacher.satisfied(good) and not teacher.satisfied(bad)
    assert teacher.green_light([bad, good]) and not teacher.green_light([good, bad])
    assert teacher.preference(good, bad) == 1 and teacher.preference(bad, good) == -1
    assert episode_extras(good) == {"mean_tracking_error": pytest.approx(teacher.reference_error)}


def test_teacher_needs_the_visual_servo_env():
    with pytest.raises(SoaprlError, match="VisualServoEnv"):
        make_visual_servo_teacher(TeacherNoise(), np.random.default_rng(0),
                                  ContinuousCartPoleEnv())


def test_task_bundle():
    task = get_task("visual-servo")
    assert task.name == "visual-servo" and task.dt == pytest.approx(1 / 30)
    assert task.action_dim == 2
    pf, rf = task.policy_features(), task.reward_features()
    assert pf.dims == (0, 1, 2, 3) and pf.state_size == 4 and pf.n_features == 441
    assert rf.dims == (0, 1) and rf.state_size == 4 and rf.n_features == 25
    env = task.make_env(**task.default_env_options)
    assert isinstance(env, gym.Env) and env.active_joints == TEACH_JOINTS
    obs, _ = env.reset()
    assert pf(obs).shape == (441,) and pf.batch(obs[None]).shape == (1, 441)
    teacher = task.make_teacher(preset("noisy", dt=task.dt), np.random.default_rng(0), env)
    ctrl = IBVSController(env.param_array, env.active_joints)
    assert task.solved(_episode(rollout_states(env, ctrl)))
    assert not task.solved(_episode(rollout_states(env, lambda s: np.zeros(2))))
    assert teacher.noise.delay_steps == 0
    transfer = task.make_env(**TRANSFER_ENV_OPTIONS)
    assert transfer.active_joints == TRANSFER_JOINTS
    assert get_task("visual-servo").default_env_options == {"active_joints": TEACH_JOINTS}


def test_noisy_teacher_teaches_the_taught_pair(tmp_path):
    # Integration with the teaching loop (Algorithm 3): the issue asks for a policy within
    # 2x the reference; the simulated teacher stops at 1.5x. The taught policy is useless on
    # the transfer pair, which is why transfer needs RL.
    from soaprl.teaching import TeachConfig, teach

    result = teach(TeachConfig(task="visual-servo", teacher="noisy", seed=0, max_episodes=30),
                   tmp_path / "session.sqlite")
    episodes = result.session.episodes
    reference = reference_tracking_error(VisualServoEnv())
    assert episodes[-1].green_light and len(episodes) <= 20
    assert mean_tracking_error(episodes[-1].states) <= 1.5 * reference
    env = VisualServoEnv(**TRANSFER_ENV_OPTIONS)
    policy = result.policy
    reused = mean_tracking_error(rollout_states(env, lambda s: policy.predict(s[:4])))
    assert reused > 5 * reference
