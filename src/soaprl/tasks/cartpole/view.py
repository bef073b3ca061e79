"""The cart-pole in the keyboard window: the cart and pole drawn, left/right push the cart."""

from __future__ import annotations

from typing import Any

from soaprl.teachers.view import TaskView, observe_prefix


def cartpole_view(env: Any) -> TaskView:
    """The cart and pole drawn for a state; left/right push the cart (h = -1/+1)."""
    from soaprl.tasks.cartpole.render import HEIGHT, WIDTH, draw_cartpole

    params = env.unwrapped.params
    return TaskView(
        task="cartpole",
        size=(WIDTH, HEIGHT),
        draw=lambda state: draw_cartpole(state, params),
        observe=observe_prefix(4),
        directions={"left": (0, -1), "right": (0, +1)},
        hints={"horizontal": "push the cart"},
        outcome=lambda ep: f"balanced {ep.length} steps",
    )
