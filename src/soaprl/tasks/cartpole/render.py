"""Drawing of the cart-pole into an RGB array with numpy only (no display needed)."""

from __future__ import annotations

import numpy as np

from soaprl.tasks.cartpole.physics import CartPoleParams

WIDTH, HEIGHT = 600, 400
BACKGROUND = (255, 255, 255)
CART_COLOUR = (40, 40, 40)
POLE_COLOUR = (202, 152, 101)
TRACK_COLOUR = (120, 120, 120)


def draw_cartpole(state: np.ndarray, params: CartPoleParams) -> np.ndarray:
    """An (HEIGHT, WIDTH, 3) uint8 image: track, cart and pole for ``state``."""
    img = np.empty((HEIGHT, WIDTH, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    world_width = params.x_threshold * 2
    scale = WIDTH / world_width
    track_y = int(HEIGHT * 0.7)
    img[track_y : track_y + 2, :] = TRACK_COLOUR
    cart_x = int(state[0] * scale + WIDTH / 2)
    cart_w, cart_h = 50, 30
    x0, x1 = max(cart_x - cart_w // 2, 0), min(cart_x + cart_w // 2, WIDTH)
    y0, y1 = track_y - cart_h, track_y
    if x0 < x1:
        img[y0:y1, x0:x1] = CART_COLOUR
    pole_len = scale * 2 * params.half_length
    theta = state[2]
    ts = np.linspace(0.0, 1.0, int(pole_len) + 1)
    px = cart_x + ts * pole_len * np.sin(theta)
    py = y0 - ts * pole_len * np.cos(theta)
    for dx in range(-4, 5):
        cols = np.clip((px + dx).astype(int), 0, WIDTH - 1)
        rows = np.clip(py.astype(int), 0, HEIGHT - 1)
        img[rows, cols] = POLE_COLOUR
    return img
