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


def cartpole_outcome(episode: Any) -> str:
    """How a cart-pole episode ended, in the words of the person who taught it."""
    if episode.terminated:
        return f"The pole fell after {episode.length} steps."
    return f"Balanced for the whole episode ({episode.length} steps)."
