"""MountainCarContinuous-v0 for soaprl: the reference controller and the success tests.

The car's engine is too weak to drive up the right hill from the valley: it must rock back
and forth to build momentum. The state soaprl sees is the observation (position, velocity).
"""

from __future__ import annotations

import numpy as np

GOAL = 0.45
#: Push along the velocity; from rest, push left first (the left slope gives the run-up).
MIN_SPEED = 1e-4


def pump(state: np.ndarray) -> np.ndarray:
    """Reference force: full throttle in the direction the car moves (energy pumping)."""
    velocity = float(state[1])
    if abs(velocity) < MIN_SPEED:
        return np.array([-1.0])
    return np.array([1.0 if velocity > 0 else -1.0])


#: The green light needs the policy to drive on its own: at most this fraction of steps corrected.
MAX_CORRECTED = 0.05


def reached(episode) -> bool:  # noqa: ANN001
    """The green light: the car reached the flag (the env ended the episode there) with the
    teacher correcting at most MAX_CORRECTED of the steps (a car pushed there by the teacher's
    corrections in the first episode has not learned to drive yet)."""
    corrected = np.count_nonzero(np.asarray(episode.corrections)) / max(1, episode.length)
    return bool(episode.terminated) and corrected <= MAX_CORRECTED


def missed(episode) -> bool:  # noqa: ANN001
    """The failure of RL restarts: the episode ran out of time before the flag."""
    return not episode.terminated


def progress(states: np.ndarray) -> np.ndarray:
    """An engineered reward over states, for EPIC: height on the hill plus kinetic energy."""
    position, velocity = states[:, 0], states[:, 1]
    height = np.sin(3 * position) * 0.45 + 0.55
    return height + 0.5 * (velocity / 0.07) ** 2


def place(env, state: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """Start hook: put the car at (position, velocity) = ``state``; the observation there."""
    env.unwrapped.state = np.array(state, dtype=np.float32)
    return np.array(state, dtype=np.float32)
