"""What the keyboard window shows of a task: its picture, the direction keys, the outcome line.

A task supplies its own `TaskView` (``Task.keyboard_view``), which draws a picture from
a state, or gets `generic_view`, which shows the live ``rgb_array`` frame of the env
being taught.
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
    live_env: Any = None
    """The env whose current frame ``draw`` shows; the teaching loop must step this one.
    None: ``draw`` pictures the state it is given (the built-in tasks' own renderers)."""


def observe_prefix(n: int) -> Callable[[np.ndarray], np.ndarray]:
    """The first ``n`` entries of a full state (the observation of soaprl's own envs)."""
    return lambda state: np.asarray(state, dtype=np.float64)[:n]


def generic_view(name: str, env: Any, keys: Mapping[str, tuple[int, int]] | None = None) -> TaskView:
    """The live ``rgb_array`` frame of ``env`` itself, for any gymnasium env.

    The view cannot rebuild a picture from a state vector (an env's observation is rarely its
    full internal state), so it draws whatever ``env`` shows now: the teaching loop must step
    this very env, which the view hands over as `TaskView.live_env` (the keyboard teacher
    passes it on as ``teacher.env``). ``keys`` maps direction actions (left, right, up, down)
    to (action dimension, sign of h); by default left/right correct dimension 0 and down/up
    dimension 1.
    """
    inner = env.unwrapped
    if getattr(inner, "render_mode", None) != "rgb_array":
        raise SoaprlError(f"the keyboard teacher cannot draw task {name!r}: its env must be made "
                          "with render_mode='rgb_array'")

    def draw(state: np.ndarray) -> np.ndarray:
        frame = env.render()
        if frame is None:
            raise SoaprlError(f"task {name!r}: the env's render() returned no rgb_array frame")
        return np.asarray(frame, dtype=np.uint8)

    obs_size = int(np.prod(env.observation_space.shape))
    n_act = int(np.prod(env.action_space.shape))
    default = {"left": (0, -1), "right": (0, +1), "down": (1, -1), "up": (1, +1)}
    directions = dict(keys) if keys else {k: v for k, v in default.items() if v[0] < n_act}
    hints = {}
    for axis, pair in (("horizontal", ("left", "right")), ("vertical", ("down", "up"))):
        dims = sorted({directions[d][0] for d in pair if d in directions})
        if dims:
            hints[axis] = "correct action " + "/".join(str(d) for d in dims)
    env.reset()  # many envs cannot render before their first reset
    height, width = draw(np.zeros(obs_size)).shape[:2]
    return TaskView(
        task=name,
        size=(width, height),
        draw=draw,
        observe=observe_prefix(obs_size),
        directions=directions,
        hints=hints,
        outcome=lambda ep: f"{ep.length} steps, return {ep.baseline_return:.1f}",
        live_env=env,
    )
