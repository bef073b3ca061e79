"""The visual-servo task's engineered reward (eq. 8) and its EPIC state distribution."""

from __future__ import annotations

import numpy as np

from soaprl.task import ReferenceReward


def visual_servo_baseline_reward(states: np.ndarray) -> np.ndarray:
    """Eq. 8: -100 times the target's distance from the image centre, per state."""
    s = np.atleast_2d(np.asarray(states, dtype=np.float64))
    return -100.0 * np.hypot(s[:, 0], s[:, 1])


def visual_servo_reference_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """n observations uniform over the image (x, y in [-1, 1]), image velocities in [-1, 1]."""
    return rng.uniform(-1.0, 1.0, size=(int(n), 4))


REFERENCE = ReferenceReward(
    visual_servo_baseline_reward,
    visual_servo_reference_states,
    "-100 |image position| (eq. 8); EPIC over uniform positions in the image",
)
