"""The cart-pole's engineered reward (+1 while the pole is up) and its EPIC state distribution."""

from __future__ import annotations

import numpy as np

from soaprl.task import ReferenceReward

CARTPOLE_X_LIMIT = 2.4
CARTPOLE_THETA_LIMIT = 12 * 2 * np.pi / 360
#: Half-widths of the uniform box of the cart-pole's EPIC distribution (x, xdot, theta, thetadot).
CARTPOLE_EPIC_BOX = (2 * CARTPOLE_X_LIMIT, 3.0, 2 * CARTPOLE_THETA_LIMIT, 3.0)


def cartpole_baseline_reward(states: np.ndarray) -> np.ndarray:
    """+1 while the pole is up (|x| <= 2.4, |theta| <= 12 deg), else 0, per state."""
    s = np.atleast_2d(np.asarray(states, dtype=np.float64))
    alive = (np.abs(s[:, 0]) <= CARTPOLE_X_LIMIT) & (np.abs(s[:, 2]) <= CARTPOLE_THETA_LIMIT)
    return alive.astype(np.float64)


def cartpole_reference_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """n states uniform over `CARTPOLE_EPIC_BOX` (the documented EPIC distribution)."""
    half = np.asarray(CARTPOLE_EPIC_BOX)
    return rng.uniform(-half, half, size=(int(n), 4))


def cartpole_failed(states: np.ndarray) -> np.ndarray:
    """True where the pole is down or the cart off the track (the episode has ended)."""
    return cartpole_baseline_reward(states) == 0.0


REFERENCE = ReferenceReward(
    cartpole_baseline_reward,
    cartpole_reference_states,
    "+1 per step while the pole is up; EPIC over uniform states in twice the failure box",
    terminal=cartpole_failed,
)
