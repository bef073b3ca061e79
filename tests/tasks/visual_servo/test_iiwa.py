"""iiwa 14 R820 kinematics: DH forward kinematics against an independent model, Jacobian."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from soaprl.errors import SoaprlError
from soaprl.tasks.visual_servo.iiwa import (
    N_JOINTS,
    Q_MAX,
    QDOT_MAX,
    check_joint_indices,
    check_q,
    check_within_limits,
    fk_frames,
    flange_pose,
    geometric_jacobian,
    tool_pose,
)

# The documented table (DESIGN.md), restated here so the test does not read the module's.
ALPHA = [-math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, math.pi / 2, 0.0]
D = [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126]


def _homogeneous(rot: np.ndarray | None = None, trans=(0.0, 0.0, 0.0)) -> np.ndarray:
    out = np.eye(4)
    if rot is not None:
        out[:3, :3] = rot
    out[:3, 3] = trans
    return out


def independent_fk(q: np.ndarray) -> list[np.ndarray]:
    """Standard DH as a product of elementary motions, rotations from scipy (not the kernel)."""
    poses = [np.eye(4)]
    for qi, d, alpha in zip(q, D, ALPHA, strict=True):
        link = (
            _homogeneous(Rotation.from_euler("z", qi).as_matrix())
            @ _homogeneous(trans=(0.0, 0.0, d))
            @ _homogeneous(trans=(0.0, 0.0, 0.0))  # a = 0 for every link
            @ _homogeneous(Rotation.from_euler("x", alpha).as_matrix())
        )
        poses.append(poses[-1] @ link)
    return poses


def random_configs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(-Q_MAX, Q_MAX, size=(n, N_JOINTS))


def test_fk_matches_independent_model_at_random_configs():
    frames = np.empty((8, 4, 4))
    for q in random_configs(300, seed=0):
        fk_frames(q, frames)
        expected = independent_fk(q)
        for i in range(8):
            np.testing.assert_allclose(frames[i], expected[i], atol=1e-12)


def test_fk_kernel_equals_python_twin():
    a, b = np.empty((8, 4, 4)), np.empty((8, 4, 4))
    for q in random_configs(50, seed=1):
        fk_frames(q, a)
        fk_frames.py_func(q, b)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)


def test_zero_configuration_stands_straight_up():
    pose = flange_pose(np.zeros(7))
    np.testing.assert_allclose(pose[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(pose[:3, 3], [0.0, 0.0, 0.36 + 0.42 + 0.40 + 0.126], atol=1e-15)


@pytest.mark.parametrize(
    ("q_deg", "position"),
    [
        # shoulder (A2) at 90 deg: the whole arm lies along +x at shoulder height
        ((0, 90, 0, 0, 0, 0, 0), (0.946, 0.0, 0.36)),
        # A1 turns the horizontal arm to +y
        ((90, 90, 0, 0, 0, 0, 0), (0.0, 0.946, 0.36)),
        # elbow (A4) at 90 deg: A4 turns about -y, so the forearm points to -x
        ((0, 0, 0, 90, 0, 0, 0), (-0.526, 0.0, 0.78)),
        # A2 = 30, A4 = -60: forearm horizontal at 0.36 + 0.42 cos 30 (the env's home)
        ((0, 30, 0, -60, 0, 0, -90), (0.21 + 0.526, 0.0, 0.36 + 0.42 * math.cos(math.pi / 6))),
        # wrist (A6) at 90 deg: only the 0.126 m flange swings, to +x
        ((0, 0, 0, 0, 0, 90, 0), (0.126, 0.0, 1.18)),
    ],
)
def test_hand_checked_configurations(q_deg, position):
    pose = flange_pose(np.deg2rad(q_deg))
    np.testing.assert_allclose(pose[:3, 3], position, atol=1e-12)
    np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-12)


def test_tool_pose_composes_the_mount():
    mount = _homogeneous(Rotation.from_euler("y", 0.3).as_matrix(), (0.01, -0.02, 0.05))
    out = np.empty((4, 4))
    for q in random_configs(20, seed=2):
        tool_pose(q, mount, out)
        np.testing.assert_allclose(out, independent_fk(q)[-1] @ mount, atol=1e-12)


def test_geometric_jacobian_matches_finite_differences():
    mount = _homogeneous(Rotation.from_euler("x", -0.2).as_matrix(), (0.0, 0.03, 0.05))
    jac = np.empty((6, 7))
    eps = 1e-6
    for q in random_configs(20, seed=3):
        geometric_jacobian(q, mount, jac)
        pose = independent_fk(q)[-1] @ mount
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = eps
            plus = independent_fk(q + dq)[-1] @ mount
            minus = independent_fk(q - dq)[-1] @ mount
            lin = (plus[:3, 3] - minus[:3, 3]) / (2 * eps)
            # angular velocity from R_dot R^T (skew-symmetric)
            w = ((plus[:3, :3] - minus[:3, :3]) / (2 * eps)) @ pose[:3, :3].T
            ang = np.array([w[2, 1], w[0, 2], w[1, 0]])
            np.testing.assert_allclose(jac[:3, i], lin, atol=1e-7)
            np.testing.assert_allclose(jac[3:, i], ang, atol=1e-7)


def test_limits_from_the_data_sheet():
    np.testing.assert_allclose(np.rad2deg(Q_MAX), [170, 120, 170, 120, 170, 120, 175])
    np.testing.assert_allclose(np.rad2deg(QDOT_MAX), [85, 85, 100, 75, 130, 135, 135])


def test_input_checks_are_one_line_errors():
    for bad, call in [
        ("7 entries", lambda: check_q([0.0] * 6)),
        ("finite", lambda: check_q([0.0] * 6 + [float("nan")])),
        ("outside", lambda: check_within_limits(np.deg2rad([0, 121, 0, 0, 0, 0, 0]))),
        ("out of range", lambda: check_joint_indices([0, 7], "active_joints")),
        ("out of range", lambda: check_joint_indices([-1], "active_joints")),
        ("twice", lambda: check_joint_indices([3, 3], "active_joints")),
        ("not an integer", lambda: check_joint_indices([1.5], "active_joints")),
    ]:
        with pytest.raises(SoaprlError, match=bad) as info:
            call()
        assert "\n" not in str(info.value)
    assert check_joint_indices([np.int64(2), 5, 6.0], "x") == (2, 5, 6)
    assert check_joint_indices(3.0, "x") == (3,)
    with pytest.raises(SoaprlError, match="not an integer"):
        check_joint_indices([True], "x")
    with pytest.raises(SoaprlError, match="not an integer"):
        check_joint_indices(["1"], "x")
