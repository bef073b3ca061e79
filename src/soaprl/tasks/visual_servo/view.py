"""The arm in the keyboard window: the camera image, the arrows turn the camera."""

from __future__ import annotations

from typing import Any

import numpy as np

from soaprl.teachers.view import TaskView, observe_prefix


def visual_servo_view(env: Any) -> TaskView:
    """The camera image; the arrows turn the camera the way they point.

    Which sign of h turns the camera which way depends on the joints driven, so it is read
    off the env itself: one step from home per action dimension, and the target moving right
    in the image means the camera turned left.
    """
    from soaprl.tasks.visual_servo.env import OBS_SIZE
    from soaprl.tasks.visual_servo.render import draw_camera_image
    from soaprl.tasks.visual_servo.teacher import mean_tracking_error

    inner = env.unwrapped
    params, (width, height) = inner.params, inner.image_size
    probe = type(inner)(params, active_joints=inner.active_joints, max_steps=2)
    n_dims = len(inner.active_joints)
    response = []
    for k in range(min(n_dims, 2)):
        obs0, _ = probe.reset()
        a = np.zeros(n_dims)
        a[k] = 1.0
        obs1, *_ = probe.step(a)
        response.append(float(obs1[k] - obs0[k]))  # dim 0 -> image x, dim 1 -> image y
    joint = [f"A{j + 1}" for j in inner.active_joints]
    # h = +1 on dim 0 moves the target right (x up) iff it turns the camera left.
    left = +1 if response[0] >= 0 else -1
    directions = {"left": (0, left), "right": (0, -left)}
    hints = {"horizontal": f"turn the camera ({joint[0]})"}
    if n_dims >= 2:
        # image y points down: the target moving down means the camera tilted up.
        up = +1 if response[1] >= 0 else -1
        directions |= {"up": (1, up), "down": (1, -up)}
        hints |= {"vertical": f"tilt the camera ({joint[1]})"}
    return TaskView(
        task="visual-servo",
        size=(width, height),
        draw=lambda state: draw_camera_image(state, params, width, height),
        observe=observe_prefix(OBS_SIZE),
        directions=directions,
        hints=hints,
        outcome=lambda ep: f"mean distance to the center {mean_tracking_error(ep.states):.2f}",
    )
