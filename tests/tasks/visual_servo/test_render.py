"""The camera image: shape, target at the expected pixel, image center, lost target."""

import numpy as np
import pytest

from soaprl.tasks.visual_servo.env import VisualServoEnv
from soaprl.tasks.visual_servo.render import (
    BACKGROUND,
    CENTER_COLOUR,
    LOST_COLOUR,
    SCREEN_COLOUR,
    TARGET_COLOUR,
    pixel_of,
)


def _env_holding(u: float, v: float, **kw) -> VisualServoEnv:
    env = VisualServoEnv(
        via_points=((u, v),), start_hold_s=0.0, move_s=1.0, hold_s=30.0,
        render_mode="rgb_array", **kw,
    )
    env.reset()
    for _ in range(40):
        obs, *_ = env.step(np.zeros(2))
    return env


def test_no_image_without_render_mode():
    env = VisualServoEnv()
    env.reset()
    assert env.render() is None


def test_centred_target_is_red_at_the_image_center():
    env = VisualServoEnv(render_mode="rgb_array")
    env.reset()
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert tuple(img[120, 160]) == TARGET_COLOUR
    # the screen fills the home view; the center cross shows beside the target's disk
    assert tuple(img[5, 5]) == SCREEN_COLOUR
    assert tuple(img[120, 160 + 12]) == CENTER_COLOUR


@pytest.mark.parametrize(("u", "v"), [(0.2, 0.1), (-0.3, -0.2), (0.05, 0.25)])
def test_target_drawn_at_its_observed_pixel(u, v):
    env = _env_holding(u, v)
    x, y = env.state[0], env.state[1]
    row, col = pixel_of(x, y, 320, 240)
    img = env.render()
    assert tuple(img[row, col]) == TARGET_COLOUR
    # and nowhere near the center: that pixel shows the cross
    assert tuple(img[120, 160]) == CENTER_COLOUR
    # image x to the right for positive u, image y downward for positive v
    assert (col > 160) == (u > 0) and (row < 120) == (v > 0)


def test_custom_image_size():
    env = VisualServoEnv(render_mode="rgb_array", image_size=(64, 48))
    env.reset()
    img = env.render()
    assert img.shape == (48, 64, 3) and tuple(img[24, 32]) == TARGET_COLOUR


def test_lost_target_is_an_orange_ring_on_the_edge():
    env = _env_holding(0.55, 0.0)  # beyond the right edge
    assert env.state[0] == 1.0
    img = env.render()
    ring = (img == LOST_COLOUR).all(axis=-1)
    assert ring.any()
    rows, cols = np.nonzero(ring)
    assert cols.min() >= 320 - 8 and abs(rows.mean() - 119.5) < 2
    assert not (img == TARGET_COLOUR).all(axis=-1).any()


def test_screen_border_visible_when_turned_away():
    env = VisualServoEnv(render_mode="rgb_array", active_joints=(0,))
    env.reset()
    for _ in range(30):
        env.step(np.array([1.0]))  # pan left: the screen slides to the right of the image
    img = env.render()
    assert tuple(img[5, 5]) == BACKGROUND
    assert (img == SCREEN_COLOUR).all(axis=-1)[:, -1].any()
