"""InvertedDoublePendulum-v5 (MuJoCo) for soaprl: the 6-D state, the LQR teacher, the tests.

A cart on a rail carries two hinged poles; the policy pushes the cart (one action in [-1, 1],
gear 500). The env's observation holds the sines and cosines of the two hinge angles and a
constraint force; the state soaprl sees is the 6 numbers a controller needs: the cart's
position, the two angles (the second relative to the first) and their rates. The episode
ends when the tip falls below y = 1; every reset seed shakes the start a little (uniform 0.1
on positions, normal 0.1 on rates). The task file makes the env with ``frame_skip = 2``
(a step of 0.02 s instead of 0.05 s): at 0.05 s the poles fall within 8 steps and a
correcting teacher gets too few steps in (measured: 2-4 of 5 seeds taught within 60
episodes there, against 5 of 5 at 0.02 s; examples/README.md).

The reference controller is LQR on the model linearized upright (central differences of
MuJoCo's step of 0.02 s; Q = diag(1, 20, 20, 0.1, 1, 1), R = 1, scipy's discrete Riccati
solver), computed once and written here as its gains: it balances 1000 steps from every one
of reset seeds 0-19.
"""

from __future__ import annotations

import numpy as np

#: a = -K s (clipped to the actuator's [-1, 1]), s = (x, theta1, theta2, xdot, theta1dot, theta2dot).
K = np.array([0.27128816, 3.16778553, 10.12397774, 0.45050166, 1.57990517, 1.56438925])


def pole_state(env, obs: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """(x, theta1, theta2, xdot, theta1dot, theta2dot) from the 9-entry observation."""
    return np.array([obs[0], np.arctan2(obs[1], obs[3]), np.arctan2(obs[2], obs[4]),
                     obs[5], obs[6], obs[7]])


def lqr(state: np.ndarray) -> np.ndarray:
    """The reference push: LQR about upright."""
    return np.clip(np.array([-K @ np.asarray(state, dtype=np.float64)]), -1.0, 1.0)


def balanced(episode) -> bool:  # noqa: ANN001
    """The green light: the poles stayed up for the whole episode (it was not ended)."""
    return not episode.terminated


def upright_reward(states: np.ndarray) -> np.ndarray:
    """A state reward for EPIC: poles upright and the cart near the middle."""
    s = np.asarray(states, dtype=np.float64)
    return -(s[:, 1] ** 2 + s[:, 2] ** 2 + 0.01 * s[:, 0] ** 2)
