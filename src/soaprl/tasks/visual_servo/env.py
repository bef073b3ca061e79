"""`soaprl/VisualServo-v0`: an iiwa with an eye-in-hand camera tracks a target on a screen.

Scene (base frame, metres): the robot stands at the origin, z up. A vertical screen faces it
at x = 1.6 m; screen coordinates (u, v) run right and up as the robot sees them (u = -y_world,
v = z_world). A target dot moves on the screen through three via points, stopping at each,
along minimum-jerk segments. A pinhole camera is bolted to the media flange; its frame has x
to the image's right, y down, z along the optical axis.

Observation (float64): (x, y, xdot, ydot), the target's normalized image coordinates,
x = X / (Z tan(hfov/2)), y = Y / (Z tan(vfov/2)) with (X, Y, Z) the target in the camera
frame, so +-1 are the frame's edges; velocities are finite differences of those per second.
**Leaving the frame**: each coordinate is clipped to [-1, 1], so the target is reported on the
edge where it left, and ``info["in_view"]`` is False; the unclipped values are in
``info["state"]``. A target behind the camera (depth <= ``Z_MIN``) is reported where its
direction (X, Y) meets the frame's edge.

Action: normalized velocities a in [-1, 1] of the active joints; joint i turns at
a * velocity_scale * QDOT_MAX[i]. Locked and inactive joints hold their angle. Positions are
clipped to the joint limits. Reward (eq. 8 of the paper): r = -100 sqrt(x^2 + y^2) on the
clipped coordinates. Fixed duration: 600 steps at 30 Hz, truncation only.

The step is the numba kernel `visual_servo_step`; ``.py_func`` is its Python twin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numba import njit

from soaprl.errors import SoaprlError
from soaprl.tasks.visual_servo.iiwa import (
    N_JOINTS,
    Q_MAX,
    QDOT_MAX,
    check_joint_indices,
    check_q,
    check_within_limits,
    tool_pose,
)
from soaprl.tasks.visual_servo.render import draw_camera_image

DT = 1.0 / 30.0
DEFAULT_MAX_STEPS = 600
#: Joints taught (A1 pan, A4 tilt) and the pair left active when those are locked (A3, A6).
TEACH_JOINTS = (0, 3)
TRANSFER_JOINTS = (2, 5)
#: Reward scale of eq. 8.
REWARD_SCALE = 100.0
#: A target at a depth at or below this (m) is behind the camera.
Z_MIN = 1e-6

from soaprl.tasks.visual_servo.layout import (  # noqa: E402  (re-exported: the env's layout)
    OBS_SIZE,
    P_CENTER,
    P_DT,
    P_QDOT,
    P_QMAX,
    P_TANX,
    P_TANY,
    P_TOOL,
    P_U,
    P_V,
    PARAMS_SIZE,
    S_DEPTH,
    S_IN_VIEW,
    S_Q,
    S_STEP,
    S_TDU,
    S_TDV,
    S_TU,
    S_TV,
    S_X,
    S_XD,
    S_XRAW,
    S_Y,
    S_YD,
    S_YRAW,
    SCREEN_U,
    SCREEN_V,
    STATE_SIZE,
)

HOME_Q_DEG = (0.0, 30.0, 0.0, -60.0, 0.0, 0.0, -90.0)
#: At home the forearm is horizontal and the flange looks along +x at this height
#: (0.36 + 0.42 cos 30 deg), with image x along -y_world and image y down: upright.
HOME_HEIGHT = 0.36 + 0.42 * math.cos(math.radians(30.0))


def _default_vfov() -> float:
    # a 4:3 frame with a 60 deg horizontal field of view
    return math.degrees(2.0 * math.atan(0.75 * math.tan(math.radians(30.0))))


def _as_tuples(arr: np.ndarray) -> tuple:
    return tuple(_as_tuples(a) if a.ndim else float(a) for a in arr)


@dataclass(frozen=True)
class VisualServoParams:
    """Geometry and timing of the visual-servoing scene (see the module docstring)."""

    home_q_deg: tuple[float, ...] = HOME_Q_DEG
    """Start configuration (deg); locked joints stay here."""
    camera_xyz: tuple[float, float, float] = (0.0, 0.0, 0.05)
    """Camera origin in the flange frame (m)."""
    camera_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Camera orientation in the flange frame, R = Rz(yaw) Ry(pitch) Rx(roll) (deg)."""
    hfov_deg: float = 60.0
    """Horizontal field of view (deg)."""
    vfov_deg: float = field(default_factory=_default_vfov)
    """Vertical field of view (deg); the default makes a 4:3 frame."""
    screen_center: tuple[float, float, float] = (1.6, 0.0, HOME_HEIGHT)
    """Screen center in the base frame (m); the home camera looks straight at it."""
    screen_size: tuple[float, float] = (1.2, 0.8)
    """Screen width and height (m); via points must lie on it."""
    via_points: tuple[tuple[float, float], ...] = ((0.35, 0.18), (-0.35, 0.18), (0.0, -0.22))
    """Where the target stops, screen (u, v) in m; it starts and ends at the center."""
    start_hold_s: float = 0.5
    """Time the target rests at the center before it moves (s)."""
    move_s: float = 3.0
    """Duration of each minimum-jerk move between stops (s)."""
    hold_s: float = 2.5
    """Time the target rests at each via point (s)."""
    velocity_scale: float = 0.3
    """Fraction of each joint's velocity limit reached at |a| = 1."""
    dt: float = DT
    """Seconds per step."""

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise SoaprlError(
                    f"visual-servo parameter {name} must be numbers, got {value!r}"
                ) from None
            if not np.all(np.isfinite(arr)):
                raise SoaprlError(f"visual-servo parameter {name} must be finite, got {value}")
            # JSON gives lists: store tuples so the frozen params stay hashable and comparable
            object.__setattr__(
                self, name, float(arr) if arr.ndim == 0 else _as_tuples(arr)
            )
        if len(self.home_q_deg) != N_JOINTS:
            raise SoaprlError(f"home_q_deg must have {N_JOINTS} entries")
        check_within_limits(np.deg2rad(self.home_q_deg), "home_q_deg")
        if len(self.camera_xyz) != 3 or len(self.camera_rpy_deg) != 3:
            raise SoaprlError("camera_xyz and camera_rpy_deg must have 3 entries each")
        if len(self.screen_center) != 3 or len(self.screen_size) != 2:
            raise SoaprlError("screen_center needs 3 entries and screen_size 2")
        for name in ("hfov_deg", "vfov_deg"):
            if not 0.0 < getattr(self, name) < 180.0:
                raise SoaprlError(f"{name} must be in (0, 180), got {getattr(self, name)}")
        if not 0.0 < self.velocity_scale <= 1.0:
            raise SoaprlError(f"velocity_scale must be in (0, 1], got {self.velocity_scale}")
        if min(self.screen_size) <= 0 or self.dt <= 0 or self.move_s <= 0:
            raise SoaprlError("screen_size, dt and move_s must be positive")
        if self.start_hold_s < 0 or self.hold_s < 0:
            raise SoaprlError("start_hold_s and hold_s must be >= 0")
        if not self.via_points or any(len(p) != 2 for p in self.via_points):
            raise SoaprlError("via_points must be a non-empty list of (u, v) pairs")
        half_w, half_h = self.screen_size[0] / 2, self.screen_size[1] / 2
        for p in self.via_points:
            if abs(p[0]) > half_w or abs(p[1]) > half_h:
                raise SoaprlError(f"via point {tuple(p)} is off the {self.screen_size} m screen")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)

    @property
    def home_q(self) -> np.ndarray:
        """Home configuration in rad."""
        return np.deg2rad(np.asarray(self.home_q_deg, dtype=np.float64))

    def camera_mount(self) -> np.ndarray:
        """The 4x4 flange -> camera transform."""
        r, p, y = np.deg2rad(self.camera_rpy_deg)
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        rot = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array(
            [[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]]
        ) @ np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        out = np.eye(4)
        out[:3, :3] = rot
        out[:3, 3] = self.camera_xyz
        return out

    def as_array(self) -> np.ndarray:
        """The kernel parameter vector (layout ``P_*``)."""
        out = np.zeros(PARAMS_SIZE)
        out[P_DT] = self.dt
        out[P_QMAX : P_QMAX + 7] = Q_MAX
        out[P_QDOT : P_QDOT + 7] = QDOT_MAX * self.velocity_scale
        out[P_TOOL : P_TOOL + 16] = self.camera_mount().reshape(-1)
        out[P_TANX] = math.tan(math.radians(self.hfov_deg) / 2)
        out[P_TANY] = math.tan(math.radians(self.vfov_deg) / 2)
        out[P_CENTER : P_CENTER + 3] = self.screen_center
        out[P_U : P_U + 3] = SCREEN_U
        out[P_V : P_V + 3] = SCREEN_V
        return out

    def path_knots(self) -> np.ndarray:
        """(K, 3) knots [t, u, v]: minimum-jerk moves between consecutive knots."""
        knots = [(0.0, 0.0, 0.0)]
        t = self.start_hold_s
        if t > 0:
            knots.append((t, 0.0, 0.0))
        for u, v in self.via_points:
            t += self.move_s
            knots.append((t, float(u), float(v)))
            if self.hold_s > 0:
                t += self.hold_s
                knots.append((t, float(u), float(v)))
        knots.append((t + self.move_s, 0.0, 0.0))
        return np.array(knots, dtype=np.float64)


# --- kernels --------------------------------------------------------------------------------


@njit(cache=True)
def target_at(path: np.ndarray, t: float, out: np.ndarray) -> None:
    """Target (u, v, du, dv) on the screen at time ``t`` into ``out`` (rests after the end)."""
    k = path.shape[0]
    if t <= path[0, 0] or k == 1:
        out[0], out[1], out[2], out[3] = path[0, 1], path[0, 2], 0.0, 0.0
        return
    for i in range(k - 1):
        t0 = path[i, 0]
        t1 = path[i + 1, 0]
        if t < t1:
            span = t1 - t0
            s = (t - t0) / span
            # minimum jerk: zero velocity and acceleration at both ends, so the target
            # really stops at each knot
            blend = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
            dblend = 30.0 * s * s * (1.0 - s) * (1.0 - s) / span
            du = path[i + 1, 1] - path[i, 1]
            dv = path[i + 1, 2] - path[i, 2]
            out[0] = path[i, 1] + blend * du
            out[1] = path[i, 2] + blend * dv
            out[2] = dblend * du
            out[3] = dblend * dv
            return
    out[0], out[1], out[2], out[3] = path[k - 1, 1], path[k - 1, 2], 0.0, 0.0


@njit(cache=True)
def target_in_camera(q: np.ndarray, u: float, v: float, params: np.ndarray,
                     out: np.ndarray) -> None:
    """The screen point (u, v) in the camera frame (X, Y, Z) for joint angles ``q``."""
    tool = params[P_TOOL : P_TOOL + 16].copy().reshape((4, 4))
    cam = np.empty((4, 4))
    tool_pose(q, tool, cam)
    d = np.empty(3)
    for r in range(3):
        world = params[P_CENTER + r] + u * params[P_U + r] + v * params[P_V + r]
        d[r] = world - cam[r, 3]
    for c in range(3):
        out[c] = cam[0, c] * d[0] + cam[1, c] * d[1] + cam[2, c] * d[2]


@njit(cache=True)
def _observe(state: np.ndarray, params: np.ndarray) -> None:
    # Projection of the target for the joints and target already in ``state``.
    p = np.empty(3)
    target_in_camera(state[S_Q : S_Q + 7], state[S_TU], state[S_TV], params, p)
    if p[2] > Z_MIN:
        xr = p[0] / (p[2] * params[P_TANX])
        yr = p[1] / (p[2] * params[P_TANY])
    else:
        # Behind the camera there is no projection; report where the target's direction
        # meets the frame's edge, so the error stays maximal along that axis instead of
        # shrinking near the optical axis (which would reward looking away).
        xr = p[0] / params[P_TANX]
        yr = p[1] / params[P_TANY]
        m = max(abs(xr), abs(yr))
        if m < 1e-300:
            xr, yr, m = 1.0, 0.0, 1.0
        xr /= m
        yr /= m
    state[S_XRAW] = xr
    state[S_YRAW] = yr
    state[S_DEPTH] = p[2]
    inside = p[2] > Z_MIN and abs(xr) <= 1.0 and abs(yr) <= 1.0
    state[S_IN_VIEW] = 1.0 if inside else 0.0
    state[S_X] = min(max(xr, -1.0), 1.0)
    state[S_Y] = min(max(yr, -1.0), 1.0)


@njit(cache=True)
def visual_servo_reset(q0: np.ndarray, params: np.ndarray, path: np.ndarray,
                       out: np.ndarray) -> None:
    """The full state at step 0 with joints ``q0`` into ``out`` (image velocity 0)."""
    for i in range(out.shape[0]):
        out[i] = 0.0
    for i in range(7):
        out[S_Q + i] = q0[i]
    tgt = np.empty(4)
    target_at(path, 0.0, tgt)
    out[S_TU], out[S_TV], out[S_TDU], out[S_TDV] = tgt[0], tgt[1], tgt[2], tgt[3]
    _observe(out, params)


@njit(cache=True)
def visual_servo_step(state: np.ndarray, action: np.ndarray, active: np.ndarray,
                      params: np.ndarray, path: np.ndarray, out: np.ndarray) -> float:
    """Advance ``state`` one step under normalized joint velocities ``action`` into ``out``.

    ``action[k]`` (clipped to [-1, 1]) drives joint ``active[k]``; other joints hold. Returns
    the baseline reward of eq. 8 for the new state.
    """
    dt = params[P_DT]
    for i in range(STATE_SIZE):
        out[i] = state[i]
    for k in range(active.shape[0]):
        j = active[k]
        a = min(max(action[k], -1.0), 1.0)
        qj = state[S_Q + j] + dt * a * params[P_QDOT + j]
        lim = params[P_QMAX + j]
        out[S_Q + j] = min(max(qj, -lim), lim)
    step = state[S_STEP] + 1.0
    out[S_STEP] = step
    tgt = np.empty(4)
    target_at(path, step * dt, tgt)
    out[S_TU], out[S_TV], out[S_TDU], out[S_TDV] = tgt[0], tgt[1], tgt[2], tgt[3]
    _observe(out, params)
    out[S_XD] = (out[S_X] - state[S_X]) / dt
    out[S_YD] = (out[S_Y] - state[S_Y]) / dt
    return -REWARD_SCALE * math.sqrt(out[S_X] * out[S_X] + out[S_Y] * out[S_Y])


# --- the env --------------------------------------------------------------------------------


def resolve_active_joints(
    active_joints: Sequence[int] | None, locked_joints: Sequence[int]
) -> tuple[int, ...]:
    """Active joints: ``active_joints`` (all if None) minus ``locked_joints``, validated."""
    locked = check_joint_indices(locked_joints, "locked_joints")
    chosen = tuple(range(N_JOINTS)) if active_joints is None else check_joint_indices(
        active_joints, "active_joints"
    )
    active = tuple(j for j in chosen if j not in locked)
    if not active:
        raise SoaprlError(
            f"locked joints {list(locked)} leave no active joint of {list(chosen)}"
        )
    return active


class VisualServoEnv(gym.Env):
    """Track a target on a screen with an eye-in-hand camera (see the module docstring).

    ``active_joints`` (default A1, A4) are driven by the action, minus any ``locked_joints``;
    ``active_joints=None`` means every joint not locked. ``init_q_noise`` (rad) perturbs the
    active joints' start angles uniformly, from the env's seeded generator.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        params: VisualServoParams | None = None,
        *,
        active_joints: Sequence[int] | None = TEACH_JOINTS,
        locked_joints: Sequence[int] = (),
        max_steps: int = DEFAULT_MAX_STEPS,
        init_q_noise: float = 0.0,
        render_mode: str | None = None,
        image_size: tuple[int, int] = (320, 240),
        **param_overrides: Any,
    ) -> None:
        base = params or VisualServoParams()
        try:
            self.params = VisualServoParams(**{**base.to_dict(), **param_overrides})
        except TypeError as exc:  # an unknown keyword
            raise SoaprlError(f"visual-servo env: {exc}") from None
        self.active_joints = resolve_active_joints(active_joints, locked_joints)
        self.locked_joints = tuple(j for j in range(N_JOINTS) if j not in self.active_joints)
        if max_steps < 1:
            raise SoaprlError(f"max_steps must be >= 1, got {max_steps}")
        if not (math.isfinite(init_q_noise) and init_q_noise >= 0):
            raise SoaprlError(f"init_q_noise must be >= 0, got {init_q_noise}")
        if render_mode not in (None, "rgb_array"):
            raise SoaprlError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        if len(image_size) != 2 or min(image_size) < 8:
            raise SoaprlError(f"image_size must be (width, height) >= 8 px, got {image_size}")
        self.max_steps = int(max_steps)
        self.init_q_noise = float(init_q_noise)
        self.render_mode = render_mode
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.param_array = self.params.as_array()
        self.path = self.params.path_knots()
        self.active = np.asarray(self.active_joints, dtype=np.int64)
        self.home_q = self.params.home_q
        self._check_camera_sees_screen()
        high = np.array([1.0, 1.0, 2.0 / self.params.dt, 2.0 / self.params.dt])
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float64)
        self.action_space = gym.spaces.Box(
            -1.0, 1.0, shape=(len(self.active_joints),), dtype=np.float32
        )
        self.state = np.zeros(STATE_SIZE)
        self._next = np.zeros(STATE_SIZE)
        self._action = np.zeros(len(self.active_joints))

    def _check_camera_sees_screen(self) -> None:
        # A mis-mounted camera would give an env whose observations are pinned to the frame's
        # edge from the start: refuse it with the reason instead.
        state = np.zeros(STATE_SIZE)
        visual_servo_reset(self.home_q, self.param_array, self.path, state)
        center = np.asarray(self.params.screen_center)
        normal = np.cross(SCREEN_U, SCREEN_V)
        cam = self.camera_pose(state)
        if float(np.dot(cam[:3, 3] - center, normal)) <= 0.0:
            raise SoaprlError("camera pose cannot see the screen: the camera is behind it")
        where = "at the home configuration the screen center is"
        if state[S_DEPTH] <= Z_MIN:
            raise SoaprlError(f"camera pose cannot see the screen: {where} behind the camera")
        if state[S_IN_VIEW] < 0.5:
            raise SoaprlError(
                f"camera pose cannot see the screen: {where} outside the frame "
                f"(x={state[S_XRAW]:.2f}, y={state[S_YRAW]:.2f})"
            )

    def camera_pose(self, state: np.ndarray | None = None) -> np.ndarray:
        """4x4 camera pose in the base frame for ``state`` (the current one by default)."""
        s = self.state if state is None else state
        out = np.empty((4, 4))
        tool_pose(np.ascontiguousarray(s[S_Q : S_Q + 7]), self.params.camera_mount(), out)
        return out

    def initial_state(self, q0: np.ndarray | None = None) -> np.ndarray:
        """The full state at step 0 from ``q0`` (home if None), without touching the env."""
        q = self.home_q if q0 is None else q0
        out = np.zeros(STATE_SIZE)
        visual_servo_reset(q, self.param_array, self.path, out)
        return out

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode at home; ``options={"q": q0}`` (rad, 7 entries) overrides it once."""
        super().reset(seed=seed)
        if options and "q" in options:
            q = check_q(options["q"], "reset q")
            check_within_limits(q, "reset q")
        else:
            q = self.home_q.copy()
            if self.init_q_noise > 0:
                q[self.active] += self.np_random.uniform(
                    -self.init_q_noise, self.init_q_noise, size=self.active.shape[0]
                )
                q = np.clip(q, -Q_MAX, Q_MAX)
        visual_servo_reset(q, self.param_array, self.path, self.state)
        return self.state[:OBS_SIZE].copy(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move the active joints at ``action`` (normalized velocities) for one step."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape[0] != self._action.shape[0]:
            raise SoaprlError(
                f"action must have {self._action.shape[0]} entries (one per active joint), "
                f"got {a.shape[0]}"
            )
        if not np.all(np.isfinite(a)):
            raise SoaprlError(f"action must be finite, got {a.tolist()}")
        self._action[:] = a
        reward = visual_servo_step(
            self.state, self._action, self.active, self.param_array, self.path, self._next
        )
        self.state, self._next = self._next, self.state
        truncated = int(self.state[S_STEP]) >= self.max_steps
        return self.state[:OBS_SIZE].copy(), float(reward), False, truncated, self._info()

    def _info(self) -> dict[str, Any]:
        s = self.state
        return {
            "state": s.copy(),
            "in_view": bool(s[S_IN_VIEW] > 0.5),
            "tracking_error": float(math.hypot(s[S_X], s[S_Y])),
        }

    def render(self) -> np.ndarray | None:
        """The camera image (rgb_array mode): screen, via points, target, image center."""
        if self.render_mode != "rgb_array":
            return None
        return draw_camera_image(self.state, self.params, *self.image_size)
