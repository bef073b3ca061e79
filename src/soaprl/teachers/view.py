"""What the keyboard window shows of a task: its picture, the direction keys, the outcome line.

A task supplies its own :class:`TaskView` (``Task.keyboard_view``) or gets
:func:`generic_view`, which shows the env's ``rgb_array`` frame.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.trajectory import Episode


@dataclass(frozen=True)
class TaskView:
    """How the window shows one task, and what the direction keys mean for it."""

    task: str
    """Task name, for the caption."""
    size: tuple[int, int]
    """(width, height) of the images ``draw`` returns."""
    draw: Callable[[np.ndarray], np.ndarray]
    """The task's picture for a full state (``info["state"]``): (height, width, 3) uint8."""
    observe: Callable[[np.ndarray], np.ndarray]
    """The observation (what the reward features take) inside a full state."""
    directions: Mapping[str, tuple[int, int]]
    """Direction action (left, right, up, down) -> (action dimension, sign of h)."""
    hints: Mapping[str, str]
    """Axis (``horizontal``: left/right, ``vertical``: up/down) -> what its keys do."""
    outcome: Callable[[Episode], str] = lambda ep: f"{ep.length} steps"
    """How an episode went, in a few words, for the questions after it."""


def observe_prefix(n: int) -> Callable[[np.ndarray], np.ndarray]:
    """The first ``n`` entries of a full state (the observation of soaprl's own envs)."""
    return lambda state: np.asarray(state, dtype=np.float64)[:n]


def generic_view(name: str, env: Any, keys: Mapping[str, tuple[int, int]] | None = None) -> TaskView:
    """Any env that renders ``rgb_array`` from its ``state`` attribute.

    ``keys`` maps direction actions (left, right, up, down) to (action dimension, sign of h);
    by default left/right correct dimension 0 and down/up dimension 1.
    """
    inner = env.unwrapped
    if getattr(inner, "render_mode", None) != "rgb_array":
        raise SoaprlError(f"the keyboard teacher cannot draw task {name!r}: its env must be made "
                          "with render_mode='rgb_array'")

    def draw(state: np.ndarray) -> np.ndarray:
        inner.state = np.array(state, dtype=np.float64)
        return np.asarray(inner.render(), dtype=np.uint8)

    obs_size = int(np.prod(inner.observation_space.shape))
    n_act = int(np.prod(inner.action_space.shape))
    default = {"left": (0, -1), "right": (0, +1), "down": (1, -1), "up": (1, +1)}
    directions = dict(keys) if keys else {k: v for k, v in default.items() if v[0] < n_act}
    hints = {"horizontal": "correct action 0"}
    if any(d == 1 for d, _ in directions.values()):
        hints["vertical"] = "correct action 1"
    height, width = draw(np.zeros(obs_size)).shape[:2]
    return TaskView(
        task=name,
        size=(width, height),
        draw=draw,
        observe=observe_prefix(obs_size),
        directions=directions,
        hints=hints,
    )
