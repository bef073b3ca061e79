"""`soaprl/VisualServo-v0`: gymnasium compliance, image conventions, kernel twin, bad input."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import soaprl  # noqa: F401  (registers the envs)
from soaprl.errors import SoaprlError
from soaprl.tasks.visual_servo.env import (
    DEFAULT_MAX_STEPS,
    DT,
    S_IN_VIEW,
    S_Q,
    S_TDU,
    S_TDV,
    S_TU,
    S_TV,
    S_XRAW,
    S_YRAW,
    STATE_SIZE,
    TEACH_JOINTS,
    TRANSFER_JOINTS,
    VisualServoEnv,
    VisualServoParams,
    target_at,
    target_in_camera,
    visual_servo_reset,
    visual_servo_step,
)
from soaprl.tasks.visual_servo.iiwa import Q_MAX, QDOT_MAX

HOME_DEPTH = 1.6 - (0.736 + 0.05)  # screen x minus the home camera's x


def _hold_at(u: float, v: float, **kw) -> VisualServoEnv:
    """An env whose target jumps (in 1 s) to (u, v) and rests there."""
    return VisualServoEnv(
        via_points=((u, v),), start_hold_s=0.0, move_s=1.0, hold_s=30.0, **kw
    )


def _run(env: VisualServoEnv, steps: int, action=None):
    a = np.zeros(env.action_space.shape) if action is None else np.asarray(action)
    out = None
    for _ in range(steps):
        out = env.step(a)
    return out


@pytest.mark.parametrize("options", [{}, {"active_joints": TRANSFER_JOINTS,
                                          "locked_joints": TEACH_JOINTS}])
def test_passes_check_env(options):
    env = gym.make("soaprl/VisualServo-v0", render_mode="rgb_array", **options)
    check_env(env.unwrapped, skip_render_check=False)


def test_target_at_the_image_center_observes_zero():
    env = VisualServoEnv()
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float64 and obs.shape == (4,)
    np.testing.assert_allclose(obs, 0.0, atol=1e-12)
    assert info["in_view"] and info["state"].shape == (STATE_SIZE,)
    np.testing.assert_allclose(info["state"][:4], obs)
    # still centred while the target rests, with zero reward
    obs, reward, *_ = env.step(np.zeros(2))
    np.testing.assert_allclose(obs, 0.0, atol=1e-12)
    assert reward == pytest.approx(0.0, abs=1e-9)


def test_normalized_coordinates_of_a_known_point():
    # screen u is the image's right, screen v is up (image y is down)
    env = _hold_at(0.2, 0.1)
    env.reset()
    obs, reward, *_ = _run(env, 40)
    tanx = math.tan(math.radians(30.0))
    tany = 0.75 * tanx
    expected = (0.2 / (HOME_DEPTH * tanx), -0.1 / (HOME_DEPTH * tany))
    np.testing.assert_allclose(obs[:2], expected, atol=1e-9)
    np.testing.assert_allclose(obs[2:], 0.0, atol=1e-9)
    assert reward == pytest.approx(-100.0 * math.hypot(*expected))


def test_frame_edges_are_plus_minus_one():
    tanx = math.tan(math.radians(30.0))
    env = _hold_at(HOME_DEPTH * tanx, 0.0)
    env.reset()
    obs, *_ = _run(env, 40)
    assert obs[0] == pytest.approx(1.0, abs=1e-9) and obs[1] == pytest.approx(0.0, abs=1e-9)


def test_leaving_the_frame_clips_to_the_edge_and_flags_it():
    env = _hold_at(0.55, -0.38)  # beyond the frame's right and bottom edges
    env.reset()
    obs, reward, _, _, info = _run(env, 40)
    assert obs[0] == 1.0 and obs[1] == 1.0
    assert not info["in_view"]
    assert info["state"][S_XRAW] > 1.0 and info["state"][S_YRAW] > 1.0
    assert reward == pytest.approx(-100.0 * math.sqrt(2.0))
    assert env.observation_space.contains(obs)


def test_target_behind_the_camera_lands_on_an_edge():
    env = VisualServoEnv(active_joints=(0,))
    q = env.home_q.copy()
    q[0] = math.radians(170.0)  # turned almost all the way round
    obs, info = env.reset(options={"q": q})
    assert not info["in_view"] and info["state"][-1] < 0  # negative depth
    p = np.empty(3)
    target_in_camera(q, 0.0, 0.0, env.param_array, p)
    direction = np.array([p[0] / math.tan(math.radians(30.0)), p[1] / (0.75 * math.tan(
        math.radians(30.0)))])
    np.testing.assert_allclose(obs[:2], direction / np.abs(direction).max(), atol=1e-12)
    assert env.observation_space.contains(obs)


def test_velocity_is_the_finite_difference_of_positions():
    env = VisualServoEnv()
    obs, _ = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(120):
        prev = obs
        obs, *_ = env.step(rng.uniform(-0.3, 0.3, size=2))
        np.testing.assert_allclose(obs[2:], (obs[:2] - prev[:2]) / DT, atol=1e-9)


def test_fixed_duration_truncates_at_600_and_never_terminates():
    env = VisualServoEnv()
    env.reset()
    for t in range(1, DEFAULT_MAX_STEPS + 1):
        _, _, terminated, truncated, _ = env.step(np.ones(2))
        assert not terminated
        assert truncated == (t == DEFAULT_MAX_STEPS)


def test_joint_speeds_limits_and_held_joints():
    env = VisualServoEnv(velocity_scale=0.5)
    _, info = env.reset()
    q0 = info["state"][S_Q : S_Q + 7].copy()
    _, _, _, _, info = env.step(np.array([1.0, -0.5]))
    q1 = info["state"][S_Q : S_Q + 7]
    np.testing.assert_allclose(q1[0] - q0[0], DT * 0.5 * QDOT_MAX[0])
    np.testing.assert_allclose(q1[3] - q0[3], -0.5 * DT * 0.5 * QDOT_MAX[3])
    held = [j for j in range(7) if j not in TEACH_JOINTS]
    np.testing.assert_array_equal(q1[held], q0[held])
    # actions beyond +-1 are clipped, and joints stop at their limits
    _, _, _, _, info = _run(env, 400, [5.0, -5.0])
    q = info["state"][S_Q : S_Q + 7]
    assert q[0] == pytest.approx(Q_MAX[0]) and q[3] == pytest.approx(-Q_MAX[3])


def test_json_style_options_are_accepted():
    env = VisualServoEnv(active_joints=[2, 5], locked_joints=[0, 3], via_points=[[0.1, 0.1]],
                         image_size=[64, 48])
    assert env.params.via_points == ((0.1, 0.1),) and env.active_joints == (2, 5)
    assert env.params == VisualServoParams(via_points=((0.1, 0.1),))


def test_locked_joints_leave_the_rest_active():
    env = VisualServoEnv(active_joints=None, locked_joints=TEACH_JOINTS)
    assert env.active_joints == (1, 2, 4, 5, 6) and env.action_space.shape == (5,)
    env = VisualServoEnv(active_joints=TRANSFER_JOINTS, locked_joints=TEACH_JOINTS)
    assert env.active_joints == TRANSFER_JOINTS and env.locked_joints == (0, 1, 3, 4, 6)


def test_target_path_stops_at_the_via_points_and_returns():
    params = VisualServoParams()
    path = params.path_knots()
    out = np.empty(4)
    np.testing.assert_allclose(path[-1], [20.0, 0.0, 0.0])  # back at the center at 20 s
    for u, v in params.via_points:
        rows = np.flatnonzero((path[:, 1] == u) & (path[:, 2] == v))
        assert rows.size == 2  # arrive, rest, leave
        t0, t1 = path[rows[0], 0], path[rows[1], 0]
        assert t1 - t0 == pytest.approx(params.hold_s)
        for t in np.linspace(t0, t1, 7):
            target_at(path, t, out)
            np.testing.assert_allclose(out, [u, v, 0.0, 0.0], atol=1e-12)
    # velocity is the derivative of the position, and the kernel equals its twin
    for t in np.linspace(0.0, 21.0, 211):
        a, b, c = np.empty(4), np.empty(4), np.empty(4)
        target_at(path, t, a)
        target_at.py_func(path, t, b)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-15)
        target_at(path, t + 1e-6, c)
        d = np.empty(4)
        target_at(path, t - 1e-6, d)
        np.testing.assert_allclose(a[2:], (c[:2] - d[:2]) / 2e-6, atol=1e-5)


def test_step_kernel_equals_python_twin():
    env = VisualServoEnv(active_joints=(0, 2, 3, 5))
    rng = np.random.default_rng(4)
    for _ in range(5):
        state = np.zeros(STATE_SIZE)
        twin = np.zeros(STATE_SIZE)
        q0 = rng.uniform(-0.5, 0.5, size=7) * Q_MAX
        visual_servo_reset(q0, env.param_array, env.path, state)
        visual_servo_reset.py_func(q0, env.param_array, env.path, twin)
        np.testing.assert_allclose(state, twin, rtol=0, atol=1e-13)
        a_out, b_out = np.zeros(STATE_SIZE), np.zeros(STATE_SIZE)
        for _ in range(100):
            action = rng.uniform(-1.5, 1.5, size=4)
            ra = visual_servo_step(state, action, env.active, env.param_array, env.path, a_out)
            rb = visual_servo_step.py_func(
                twin, action, env.active, env.param_array, env.path, b_out
            )
            np.testing.assert_allclose(a_out, b_out, rtol=1e-12, atol=1e-12)
            assert ra == pytest.approx(rb, rel=1e-12, abs=1e-12)
            state, a_out = a_out.copy(), state
            twin, b_out = b_out.copy(), twin


def test_env_state_follows_the_kernel():
    env = VisualServoEnv()
    _, info = env.reset()
    state = info["state"]
    out = np.zeros(STATE_SIZE)
    for _ in range(10):
        a = np.array([0.2, -0.1])
        r = visual_servo_step(state, a, env.active, env.param_array, env.path, out)
        obs, reward, _, _, info = env.step(a)
        np.testing.assert_array_equal(info["state"], out)
        np.testing.assert_array_equal(obs, out[:4])
        assert reward == r
        state = out.copy()
    assert info["state"][S_IN_VIEW] == 1.0
    # the target's screen position and velocity are in the state for the teacher
    tgt = np.empty(4)
    target_at(env.path, 10 * DT, tgt)
    np.testing.assert_allclose(info["state"][[S_TU, S_TV, S_TDU, S_TDV]], tgt)


def test_reset_noise_uses_the_seeded_generator():
    env = VisualServoEnv(init_q_noise=0.05)
    a = env.reset(seed=3)[1]["state"]
    b = env.reset(seed=3)[1]["state"]
    c = env.reset(seed=4)[1]["state"]
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    held = [j for j in range(7) if j not in TEACH_JOINTS]
    np.testing.assert_array_equal(a[S_Q : S_Q + 7][held], env.home_q[held])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"active_joints": (0, 7)}, "out of range"),
        ({"active_joints": (-1, 3)}, "out of range"),
        ({"locked_joints": (9,)}, "out of range"),
        ({"locked_joints": TEACH_JOINTS}, "leave no active joint"),
        ({"active_joints": None, "locked_joints": tuple(range(7))}, "leave no active joint"),
        ({"camera_rpy_deg": (0.0, 180.0, 0.0)}, "cannot see the screen"),
        ({"camera_rpy_deg": (0.0, 50.0, 0.0)}, "cannot see the screen"),
        ({"screen_center": (0.5, 0.0, 0.7)}, "cannot see the screen"),
        ({"hfov_deg": 0.0}, "hfov_deg"),
        ({"hfov_deg": "wide"}, "must be numbers"),
        ({"via_points": [[0.1], [0.2, 0.3]]}, "must be numbers"),
        ({"velocity_scale": 1.5}, "velocity_scale"),
        ({"via_points": ((2.0, 0.0),)}, "off the"),
        ({"home_q_deg": (0, 130, 0, 0, 0, 0, 0)}, "outside"),
        ({"max_steps": 0}, "max_steps"),
        ({"no_such_option": 1}, "unexpected keyword"),
        ({"render_mode": "human"}, "render_mode"),
    ],
)
def test_bad_input_is_a_one_line_error(kwargs, message):
    with pytest.raises(SoaprlError, match=message) as info:
        VisualServoEnv(**kwargs)
    assert "\n" not in str(info.value)


def test_bad_actions_and_reset_options():
    env = VisualServoEnv()
    env.reset()
    with pytest.raises(SoaprlError, match="2 entries"):
        env.step(np.zeros(3))
    with pytest.raises(SoaprlError, match="finite"):
        env.step(np.array([0.0, np.nan]))
    with pytest.raises(SoaprlError, match="outside"):
        env.reset(options={"q": [3.0, 0, 0, 0, 0, 0, 0]})


def test_kernels_compose_inside_a_compiled_rollout():
    # the RL engine rolls out whole episodes in numba: the kernels must be callable there
    from numba import njit

    @njit
    def rollout(q0, gain, active, params, path, steps):  # noqa: ANN001
        state = np.zeros(STATE_SIZE)
        nxt = np.zeros(STATE_SIZE)
        action = np.zeros(active.shape[0])
        visual_servo_reset(q0, params, path, state)
        total = 0.0
        for _ in range(steps):
            action[0] = gain * state[0]  # crude P control on x only
            total += visual_servo_step(state, action, active, params, path, nxt)
            state, nxt = nxt, state
        return total, state

    env = VisualServoEnv()
    total, state = rollout(env.home_q, 2.0, env.active, env.param_array, env.path, 600)
    env.reset()
    expected = 0.0
    for _ in range(600):
        _, r, *_ = env.step(np.array([2.0 * env.state[0], 0.0]))
        expected += r
    assert total == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(state, env.state, atol=1e-12)
