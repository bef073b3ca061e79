"""Kinematics of the KUKA LBR iiwa 14 R820 from its standard Denavit-Hartenberg table.

Link i is ``Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (standard DH, Craig's "distal" form), with
the table of DESIGN.md; frame 7 is the media flange. At q = 0 the arm stands straight up and
the flange sits at z = 0.36 + 0.42 + 0.40 + 0.126 = 1.306 m with the base's orientation.

The kernels are numba functions so the env and the compiled RL rollouts share them; each
``.py_func`` is the plain-Python twin tests compare with. Joints are indexed 0..6 (the
manufacturer's A1..A7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError

N_JOINTS = 7
#: Standard DH parameters (rad, m); a = 0 for every link.
DH_ALPHA = np.array([-math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2,
                     math.pi / 2, 0.0])
DH_A = np.zeros(N_JOINTS)
DH_D = np.array([0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126])
#: Joint position limits (rad), symmetric: |q_i| <= Q_MAX[i].
Q_MAX = np.deg2rad([170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0])
#: Joint velocity limits (rad/s), symmetric.
QDOT_MAX = np.deg2rad([85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0])
#: Human names of the joints, index -> "A1".."A7".
JOINT_NAMES = tuple(f"A{i + 1}" for i in range(N_JOINTS))


@njit(cache=True)
def fk_frames(q: np.ndarray, frames: np.ndarray) -> None:
    """Poses of frames 0..7 (base .. flange) in the base frame, written into ``frames`` (8,4,4).

    The product is accumulated by hand because the DH link matrix is sparse: this is the
    step kernel's inner loop.
    """
    for r in range(4):
        for c in range(4):
            frames[0, r, c] = 1.0 if r == c else 0.0
    for i in range(7):
        ct = math.cos(q[i])
        st = math.sin(q[i])
        ca = math.cos(DH_ALPHA[i])
        sa = math.sin(DH_ALPHA[i])
        a = DH_A[i]
        d = DH_D[i]
        # A_i = Rz(q) Tz(d) Tx(a) Rx(alpha)
        m00, m01, m02, m03 = ct, -st * ca, st * sa, a * ct
        m10, m11, m12, m13 = st, ct * ca, -ct * sa, a * st
        m20, m21, m22, m23 = 0.0, sa, ca, d
        for r in range(3):
            p0 = frames[i, r, 0]
            p1 = frames[i, r, 1]
            p2 = frames[i, r, 2]
            p3 = frames[i, r, 3]
            frames[i + 1, r, 0] = p0 * m00 + p1 * m10 + p2 * m20
            frames[i + 1, r, 1] = p0 * m01 + p1 * m11 + p2 * m21
            frames[i + 1, r, 2] = p0 * m02 + p1 * m12 + p2 * m22
            frames[i + 1, r, 3] = p0 * m03 + p1 * m13 + p2 * m23 + p3
        frames[i + 1, 3, 0] = 0.0
        frames[i + 1, 3, 1] = 0.0
        frames[i + 1, 3, 2] = 0.0
        frames[i + 1, 3, 3] = 1.0


@njit(cache=True)
def tool_pose(q: np.ndarray, tool: np.ndarray, out: np.ndarray) -> None:
    """Pose of a tool rigidly fixed to the flange (``tool`` = flange->tool, 4x4) into ``out``."""
    frames = np.empty((8, 4, 4))
    fk_frames(q, frames)
    for r in range(4):
        for c in range(4):
            s = 0.0
            for k in range(4):
                s += frames[7, r, k] * tool[k, c]
            out[r, c] = s


@njit(cache=True)
def geometric_jacobian(q: np.ndarray, tool: np.ndarray, out: np.ndarray) -> None:
    """The 6x7 geometric Jacobian of the tool frame's origin, base-frame coordinates.

    Rows 0-2 map joint rates to the tool origin's linear velocity, rows 3-5 to the angular
    velocity. Joint i turns about the z axis of frame i (frame i-1 in 1-based DH wording).
    """
    frames = np.empty((8, 4, 4))
    fk_frames(q, frames)
    p = np.empty(3)
    for r in range(3):
        s = frames[7, r, 3]
        for k in range(3):
            s += frames[7, r, k] * tool[k, 3]
        p[r] = s
    for i in range(7):
        zx, zy, zz = frames[i, 0, 2], frames[i, 1, 2], frames[i, 2, 2]
        dx = p[0] - frames[i, 0, 3]
        dy = p[1] - frames[i, 1, 3]
        dz = p[2] - frames[i, 2, 3]
        out[0, i] = zy * dz - zz * dy
        out[1, i] = zz * dx - zx * dz
        out[2, i] = zx * dy - zy * dx
        out[3, i] = zx
        out[4, i] = zy
        out[5, i] = zz


def flange_pose(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """4x4 pose of the media flange in the base frame for joint angles ``q`` (rad)."""
    frames = np.empty((8, 4, 4))
    fk_frames(check_q(q), frames)
    return frames[7].copy()


def check_q(q: Sequence[float] | np.ndarray, what: str = "joint angles") -> np.ndarray:
    """A finite float64 7-vector, or a one-line [`SoaprlError`][soaprl.errors.SoaprlError] (limits not
    checked)."""
    arr = np.asarray(q, dtype=np.float64).reshape(-1)
    if arr.shape != (N_JOINTS,):
        raise SoaprlError(f"{what} must have {N_JOINTS} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise SoaprlError(f"{what} must be finite, got {arr.tolist()}")
    return arr


def check_within_limits(q: np.ndarray, what: str = "joint angles") -> None:
    """Raise a one-line [`SoaprlError`][soaprl.errors.SoaprlError] if any joint is outside its position
    limit."""
    bad = np.flatnonzero(np.abs(q) > Q_MAX + 1e-12)
    if bad.size:
        i = int(bad[0])
        raise SoaprlError(
            f"{what}: joint {i} ({JOINT_NAMES[i]}) at {math.degrees(q[i]):.1f} deg is outside "
            f"+-{math.degrees(Q_MAX[i]):.0f} deg"
        )


def check_joint_indices(joints: Sequence[int] | int, what: str) -> tuple[int, ...]:
    """Distinct joint indices in 0..6 (a single index counts as one), or a one-line error."""
    if isinstance(joints, int | float | np.number):
        joints = (joints,)
    out = []
    for j in joints:
        # integral floats pass: command lines and some JSON writers give 3.0 for 3
        integral = isinstance(j, int | np.integer) or (
            isinstance(j, float | np.floating) and float(j).is_integer()
        )
        if isinstance(j, bool) or not integral:
            raise SoaprlError(f"{what}: joint index {j!r} is not an integer (0..{N_JOINTS - 1})")
        j = int(j)
        if not 0 <= j < N_JOINTS:
            raise SoaprlError(f"{what}: joint index {j} out of range 0..{N_JOINTS - 1} (A1..A7)")
        if j in out:
            raise SoaprlError(f"{what}: joint index {j} given twice")
        out.append(j)
    return tuple(out)
