"""The ``visual-servo`` task: env, features, reference teacher and success test in one `Task`.

Teaching drives joints A1 and A4 (indices 0, 3: pan and tilt); transfer locks them and drives
A3 and A6 (indices 2, 5), which can still pan and tilt the camera but make the taught policy
useless. See docs/visual_servo.md for the measurements behind the choice.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from soaprl.features import RBFSpec
from soaprl.task import Scenario
from soaprl.tasks.visual_servo.env import TEACH_JOINTS, TRANSFER_JOINTS, VisualServoEnv
from soaprl.tasks.visual_servo.teacher import (
    SATISFIED_FACTOR,
    mean_tracking_error,
    reference_tracking_error,
)
from soaprl.trajectory import Episode

TASK_NAME = "visual-servo"
#: RL scenarios: the paper's transfer (taught joints locked) and the taught joints themselves.
SCENARIOS: dict[str, Scenario] = {
    "locked-arm": Scenario("locked-arm", "A1 + A4 locked, A3 + A6 active (the paper's transfer)",
                           {"active_joints": TRANSFER_JOINTS, "locked_joints": TEACH_JOINTS},
                           reuse=False),
    "taught-joints": Scenario("taught-joints", "A1 + A4 active, as taught", {"active_joints": TEACH_JOINTS}),
}
#: Options of the teaching env (two active joints: A1, A4).
TEACH_ENV_OPTIONS: dict[str, Any] = {"active_joints": TEACH_JOINTS}
#: Options of the transfer env: the taught joints locked, A3 and A6 active.
TRANSFER_ENV_OPTIONS: dict[str, Any] = {
    "active_joints": TRANSFER_JOINTS,
    "locked_joints": TEACH_JOINTS,
}
#: Range of the image-velocity features (normalized units per second); the target moves at
#: up to ~0.9/s in the image when nothing tracks it and far slower under tracking.
VELOCITY_RANGE = 1.0


def visual_servo_policy_features() -> RBFSpec:
    """7 x 7 x 3 x 3 normalized grid (441 features) over (x, y, xdot, ydot).

    Seven centers per image axis: with five, COACH under the ``noisy`` teacher stalls at
    ~1.6x the reference's tracking error; with seven it passes 1.5x within 7-9 episodes and
    keeps improving (docs/visual_servo.md).
    """
    v = VELOCITY_RANGE
    return RBFSpec.grid(
        dims=(0, 1, 2, 3),
        lows=(-1.0, -1.0, -v, -v),
        highs=(1.0, 1.0, v, v),
        counts=(7, 7, 3, 3),
        state_size=4,
        names=("x", "y", "xdot", "ydot"),
    )


def visual_servo_reward_features() -> RBFSpec:
    """5 x 5 normalized grid (25 features) over the image position (x, y) only."""
    return RBFSpec.grid(
        dims=(0, 1),
        lows=(-1.0, -1.0),
        highs=(1.0, 1.0),
        counts=(5, 5),
        state_size=4,
        names=("x", "y"),
    )


def make_visual_servo_env(**options: Any) -> VisualServoEnv:
    """The env with task options (``active_joints``, ``locked_joints``, scene overrides...)."""
    return VisualServoEnv(**options)


@lru_cache(maxsize=1)
def teaching_reference_error() -> float:
    """Mean tracking error of the reference controller on the default teaching env."""
    return reference_tracking_error(make_visual_servo_env(**TEACH_ENV_OPTIONS))


def solved(episode: Episode) -> bool:
    """Tracks within ``SATISFIED_FACTOR`` x the reference's error on the teaching env."""
    return mean_tracking_error(episode.states) <= SATISFIED_FACTOR * teaching_reference_error()


def episode_extras(episode: Episode) -> dict[str, float]:
    """Task scalars recorded with each taught episode (proposed ``Task.episode_extras``)."""
    return {"mean_tracking_error": mean_tracking_error(episode.states)}


__all__ = [
    "TEACH_ENV_OPTIONS",
    "TRANSFER_ENV_OPTIONS",
    "episode_extras",
    "make_visual_servo_env",
    "mean_tracking_error",
    "visual_servo_policy_features",
    "visual_servo_reward_features",
]
