"""The eye-in-hand camera's image drawn with numpy only (no display needed).

Pixel (row, col) covers normalized image coordinates x in [2 col / W - 1, 2 (col + 1) / W - 1]
and y likewise with rows, so x = -1 is the left edge and y = -1 the top edge.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from soaprl.tasks.visual_servo.iiwa import tool_pose
from soaprl.tasks.visual_servo.layout import S_IN_VIEW, S_Q, S_X, S_Y, SCREEN_U, SCREEN_V

if TYPE_CHECKING:
    from soaprl.tasks.visual_servo.env import VisualServoParams

BACKGROUND = (214, 214, 220)
SCREEN_COLOUR = (40, 44, 52)
VIA_COLOUR = (110, 110, 120)
TARGET_COLOUR = (230, 30, 30)
LOST_COLOUR = (255, 150, 0)
CENTER_COLOUR = (40, 200, 60)
TARGET_RADIUS_PX = 6


def pixel_of(x: float, y: float, width: int, height: int) -> tuple[int, int]:
    """(row, col) of the pixel containing normalized image point (x, y), clamped to the frame."""
    col = int(np.clip(np.floor((x + 1.0) / 2.0 * width), 0, width - 1))
    row = int(np.clip(np.floor((y + 1.0) / 2.0 * height), 0, height - 1))
    return row, col


def _disk(img: np.ndarray, row: float, col: float, radius: float, colour: tuple,
          ring: bool = False) -> None:
    h, w = img.shape[:2]
    r0, r1 = max(int(row - radius), 0), min(int(row + radius) + 2, h)
    c0, c1 = max(int(col - radius), 0), min(int(col + radius) + 2, w)
    if r0 >= r1 or c0 >= c1:
        return
    rr, cc = np.mgrid[r0:r1, c0:c1]
    d2 = (rr - row) ** 2 + (cc - col) ** 2
    mask = d2 <= radius * radius
    if ring:
        mask &= d2 >= (radius - 2.0) ** 2
    img[r0:r1, c0:c1][mask] = colour


def draw_camera_image(state: np.ndarray, params: VisualServoParams, width: int = 320,
                      height: int = 240) -> np.ndarray:
    """An (height, width, 3) uint8 camera image for the full simulator ``state``.

    The screen is found by casting each pixel's ray onto its plane; via points are grey dots,
    the target a red disk (an orange ring on the frame's edge when it is out of view), the
    image center a green cross.
    """
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    cam = np.empty((4, 4))
    tool_pose(np.ascontiguousarray(state[S_Q : S_Q + 7]), params.camera_mount(), cam)
    rot, origin = cam[:3, :3], cam[:3, 3]
    tanx = np.tan(np.radians(params.hfov_deg) / 2)
    tany = np.tan(np.radians(params.vfov_deg) / 2)
    center = np.asarray(params.screen_center)
    eu, ev = np.asarray(SCREEN_U), np.asarray(SCREEN_V)
    normal = np.cross(eu, ev)

    # screen: ray through each pixel center hits the plane inside the rectangle
    xs = (np.arange(width) + 0.5) / width * 2.0 - 1.0
    ys = (np.arange(height) + 0.5) / height * 2.0 - 1.0
    gx, gy = np.meshgrid(xs * tanx, ys * tany)
    rays = np.stack([gx, gy, np.ones_like(gx)], axis=-1) @ rot.T
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = ((center - origin) @ normal) / denom
    hit = origin + s[..., None] * rays
    u, v = (hit - center) @ eu, (hit - center) @ ev
    on_screen = (s > 0) & (np.abs(u) <= params.screen_size[0] / 2) & (
        np.abs(v) <= params.screen_size[1] / 2
    )
    img[on_screen] = SCREEN_COLOUR

    def project(pu: float, pv: float) -> tuple[float, float] | None:
        p = rot.T @ (center + pu * eu + pv * ev - origin)
        if p[2] <= 1e-6:
            return None
        return p[0] / (p[2] * tanx), p[1] / (p[2] * tany)

    def to_px(x: float, y: float) -> tuple[float, float]:
        return (y + 1.0) / 2.0 * height - 0.5, (x + 1.0) / 2.0 * width - 0.5

    for pu, pv in ((0.0, 0.0), *params.via_points):
        xy = project(pu, pv)
        if xy is not None and abs(xy[0]) <= 1 and abs(xy[1]) <= 1:
            _disk(img, *to_px(*xy), 2.5, VIA_COLOUR)

    # image center cross, drawn before the target so a centred target stays visible
    rc, cc = (height - 1) / 2.0, (width - 1) / 2.0
    arm = max(min(width, height) // 20, 3)
    r_lo, r_hi = int(np.floor(rc)), int(np.ceil(rc))
    c_lo, c_hi = int(np.floor(cc)), int(np.ceil(cc))
    img[r_lo : r_hi + 1, max(c_lo - arm, 0) : c_hi + arm + 1] = CENTER_COLOUR
    img[max(r_lo - arm, 0) : r_hi + arm + 1, c_lo : c_hi + 1] = CENTER_COLOUR

    in_view = state[S_IN_VIEW] > 0.5
    row, col = to_px(state[S_X], state[S_Y])
    _disk(img, row, col, TARGET_RADIUS_PX, TARGET_COLOUR if in_view else LOST_COLOUR,
          ring=not in_view)
    return img
