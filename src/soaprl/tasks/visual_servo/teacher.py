"""The simulated visual-servoing teacher: corrections toward an IBVS reference controller.

The reference is classic image-based visual servoing (Chaumette & Hutchinson 2006): the
point feature s = (x, y) should decay as s_dot = -gain * s, and the joint velocities come from
damped least squares on the point's image Jacobian restricted to the active joints,
J = L_s V J_geom, with L_s the interaction matrix, V the base-to-camera twist rotation and
J_geom the camera's geometric Jacobian. It is solved in normalized action units (each column
scaled by that joint's speed at |a| = 1), so the damping treats all joints alike, and the
result is clipped to [-1, 1].

By default the controller uses no feedforward of the target's velocity: the taught policy sees
only (x, y, xdot, ydot), and a static map from those cannot produce the joint speed a moving
target needs without some lag, so a feedforward reference would set a bar no taught policy
could meet within the teacher's tolerance. ``feedforward=True`` is there for comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.tasks.visual_servo.env import (
    OBS_SIZE,
    P_QDOT,
    P_TANX,
    P_TANY,
    P_TOOL,
    P_U,
    P_V,
    S_Q,
    S_TDU,
    S_TDV,
    S_X,
    S_Y,
    STATE_SIZE,
    VisualServoEnv,
    target_in_camera,
    visual_servo_reset,
    visual_servo_step,
)
from soaprl.tasks.visual_servo.iiwa import geometric_jacobian, tool_pose
from soaprl.teachers.base import ReferenceTeacher, TeacherNoise
from soaprl.trajectory import Episode

#: Default IBVS gain (1/s) and damping of the least-squares solve (in normalized units).
IBVS_GAIN = 5.0
IBVS_DAMPING = 0.05
#: The teacher is satisfied when an episode tracks within this factor of its own reference.
SATISFIED_FACTOR = 1.5
#: Depth floor (m) for the interaction matrix when the target is (nearly) behind the camera.
_DEPTH_FLOOR = 0.1


def mean_tracking_error(states: np.ndarray) -> float:
    """Mean normalized image distance sqrt(x^2 + y^2) over an episode's states.

    Accepts observations (T, 4) or full simulator states (T, 20): x and y are the first two
    columns of both. An empty episode has no error (0.0).
    """
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise SoaprlError(f"expected states of shape (T, >=2), got {arr.shape}")
    if arr.shape[0] == 0:
        return 0.0
    return float(np.mean(np.hypot(arr[:, S_X], arr[:, S_Y])))


def interaction_matrix(x: float, y: float, depth: float, tanx: float, tany: float) -> np.ndarray:
    """2x6 interaction matrix of a point in *normalized image* coordinates.

    Chaumette & Hutchinson's L_s for metric coordinates (x', y') = (X/Z, Y/Z) maps the camera
    twist (v, omega), in the camera frame, to (x', y')'s rate; here x = x' / tanx and
    y = y' / tany, so the rows are rescaled.
    """
    xp, yp, z = x * tanx, y * tany, depth
    lmat = np.array(
        [
            [-1.0 / z, 0.0, xp / z, xp * yp, -(1.0 + xp * xp), yp],
            [0.0, -1.0 / z, yp / z, 1.0 + yp * yp, -xp * yp, -xp],
        ]
    )
    lmat[0] /= tanx
    lmat[1] /= tany
    return lmat


def _camera_rotation_and_jacobian(state: np.ndarray, params: np.ndarray,
                                  ) -> tuple[np.ndarray, np.ndarray]:
    q = np.ascontiguousarray(state[S_Q : S_Q + 7])
    tool = params[P_TOOL : P_TOOL + 16].reshape(4, 4).copy()
    jac = np.empty((6, 7))
    geometric_jacobian(q, tool, jac)
    cam = np.empty((4, 4))
    tool_pose(q, tool, cam)
    return cam[:3, :3], jac


def image_jacobian(state: np.ndarray, params: np.ndarray, joints: Sequence[int],
                   at: tuple[float, float] | None = None) -> np.ndarray:
    """d(x, y)/dq for ``joints`` (2 x n, per rad) at the state's point, static target.

    ``at`` evaluates the interaction matrix at another image point (default: the unclipped
    projection of the target, with its depth).
    """
    rot, jac = _camera_rotation_and_jacobian(state, params)
    p = np.empty(3)
    target_in_camera(np.ascontiguousarray(state[S_Q : S_Q + 7]), state[12], state[13], params, p)
    depth = max(float(p[2]), _DEPTH_FLOOR)
    x, y = at if at is not None else (p[0] / (depth * params[P_TANX]),
                                      p[1] / (depth * params[P_TANY]))
    lmat = interaction_matrix(x, y, depth, params[P_TANX], params[P_TANY])
    # base-frame twist -> camera-frame twist
    twist = np.vstack([rot.T @ jac[:3], rot.T @ jac[3:]])
    return lmat @ twist[:, list(joints)]


def target_image_velocity(state: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Rate of (x, y) caused by the target's own motion on the screen (camera still)."""
    rot, _ = _camera_rotation_and_jacobian(state, params)
    p = np.empty(3)
    target_in_camera(np.ascontiguousarray(state[S_Q : S_Q + 7]), state[12], state[13], params, p)
    z = max(float(p[2]), _DEPTH_FLOOR)
    world_vel = state[S_TDU] * params[P_U : P_U + 3] + state[S_TDV] * params[P_V : P_V + 3]
    pd = rot.T @ world_vel
    # d(X/Z)/dt = (Xd Z - X Zd) / Z^2
    return np.array(
        [
            (pd[0] * z - p[0] * pd[2]) / (z * z) / params[P_TANX],
            (pd[1] * z - p[1] * pd[2]) / (z * z) / params[P_TANY],
        ]
    )


class IBVSController:
    """Reference IBVS: a = clip(DLS(J_a) (-gain * s - feedforward)), s the observed point.

    ``params`` is the env's kernel parameter vector and ``joints`` its active joints; called
    with the env's full simulator state (``info["state"]``).
    """

    def __init__(
        self,
        params: np.ndarray,
        joints: Sequence[int],
        *,
        gain: float = IBVS_GAIN,
        damping: float = IBVS_DAMPING,
        feedforward: bool = False,
    ) -> None:
        if not (math.isfinite(gain) and gain > 0):
            raise SoaprlError(f"IBVS gain must be positive, got {gain}")
        if not (math.isfinite(damping) and damping >= 0):
            raise SoaprlError(f"IBVS damping must be >= 0, got {damping}")
        self.params = np.asarray(params, dtype=np.float64)
        self.joints = tuple(int(j) for j in joints)
        self.gain = float(gain)
        self.damping = float(damping)
        self.feedforward = bool(feedforward)
        self._speeds = self.params[P_QDOT : P_QDOT + 7][list(self.joints)]

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """Normalized joint velocities of the active joints for the full state."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (STATE_SIZE,):
            raise SoaprlError(
                f"the IBVS controller needs the full simulator state ({STATE_SIZE} entries, "
                f"info['state']), got shape {state.shape}"
            )
        # The error is what the camera shows (clipped at the frame's edge); the Jacobian is
        # taken at that point too, which keeps the direction sensible when the target is lost.
        s = state[[S_X, S_Y]]
        jac = image_jacobian(state, self.params, self.joints, at=(s[0], s[1]))
        ja = jac * self._speeds  # per unit of normalized action
        rate = -self.gain * s
        if self.feedforward:
            rate -= target_image_velocity(state, self.params)
        gram = ja @ ja.T + self.damping**2 * np.eye(2)
        a = ja.T @ np.linalg.solve(gram, rate)
        return np.clip(a, -1.0, 1.0)


def rollout_states(env: VisualServoEnv, controller: IBVSController) -> np.ndarray:
    """Observations (T, 4) of one episode from home under ``controller``, env untouched.

    Steps the env's kernel directly so measuring the reference does not disturb the env's
    episode or its random stream.
    """
    state = np.zeros(STATE_SIZE)
    nxt = np.zeros(STATE_SIZE)
    visual_servo_reset(env.home_q, env.param_array, env.path, state)
    obs = np.empty((env.max_steps, OBS_SIZE))
    for t in range(env.max_steps):
        obs[t] = state[:OBS_SIZE]
        action = np.asarray(controller(state), dtype=np.float64)
        visual_servo_step(state, action, env.active, env.param_array, env.path, nxt)
        state, nxt = nxt, state
    return obs


def reference_tracking_error(env: gym.Env, **controller_options: float | bool) -> float:
    """Mean tracking error of the reference controller on ``env``'s joints, from home."""
    inner = env.unwrapped
    if not isinstance(inner, VisualServoEnv):
        raise SoaprlError("the visual-servo teacher needs a VisualServoEnv")
    ctrl = IBVSController(inner.param_array, inner.active_joints, **controller_options)
    return mean_tracking_error(rollout_states(inner, ctrl))


class VisualServoTeacher(ReferenceTeacher):
    """A `ReferenceTeacher` that also says what tracking it asks for."""

    def __init__(
        self,
        controller: IBVSController,
        noise: TeacherNoise,
        rng: np.random.Generator,
        *,
        outcome: Callable[[Episode], float],
        satisfied: Callable[[Episode], bool],
        reference_error: float,
        tracking_threshold: float,
    ) -> None:
        super().__init__(controller, noise, rng, outcome=outcome, satisfied=satisfied)
        self.reference_error = float(reference_error)
        """Mean tracking error of the reference controller on this env, from home."""
        self.tracking_threshold = float(tracking_threshold)
        """Mean tracking error at or below which the teacher gives the green light."""


def make_visual_servo_teacher(
    noise: TeacherNoise,
    rng: np.random.Generator,
    env: gym.Env,
    *,
    satisfied_factor: float = SATISFIED_FACTOR,
) -> VisualServoTeacher:
    """IBVS reference teacher for ``env``'s active joints.

    Preferences compare the baseline return (eq. 8). Satisfied when an episode's mean
    tracking error is within ``satisfied_factor`` times the reference controller's own on the
    same env, measured once here.
    """
    inner = env.unwrapped
    if not isinstance(inner, VisualServoEnv):
        raise SoaprlError("the visual-servo teacher needs a VisualServoEnv")
    if not (math.isfinite(satisfied_factor) and satisfied_factor > 0):
        raise SoaprlError(f"satisfied_factor must be positive, got {satisfied_factor}")
    controller = IBVSController(inner.param_array, inner.active_joints)
    reference = mean_tracking_error(rollout_states(inner, controller))
    threshold = satisfied_factor * reference

    def satisfied(ep: Episode) -> bool:
        return mean_tracking_error(ep.states) <= threshold

    return VisualServoTeacher(
        controller,
        noise,
        rng,
        outcome=lambda ep: ep.baseline_return,
        satisfied=satisfied,
        reference_error=reference,
        tracking_threshold=threshold,
    )


__all__ = [
    "IBVSController",
    "VisualServoTeacher",
    "image_jacobian",
    "interaction_matrix",
    "make_visual_servo_teacher",
    "mean_tracking_error",
    "reference_tracking_error",
    "rollout_states",
    "target_image_velocity",
]
