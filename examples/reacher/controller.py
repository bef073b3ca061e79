"""Reacher-v5 (MuJoCo) for soaprl: a two-joint arm reaching a target, 10-D state, 2 torques.

The state soaprl sees is the observation (cos q1, cos q2, sin q1, sin q2, the target's x and
y, the joint rates, and the fingertip's offset from the target, x and y) followed by the
fingertip's distance to the target, |offset| (`with_distance`): the learned rewards are over
that distance, the policy over the observation. The env's reward per step is -|offset| - |a|^2
(Reacher-v5's `reward_control_weight` is 1 in its code, though its docs say 0.1): control
effort is a third to a half of the cost. Each reset seed places the target somewhere else in a
disc of radius 0.2 m and shakes the arm's start; with the task's fixed reset seed every
episode reaches for the same target.

The reference controller is a Jacobian-transpose PD law on the fingertip (links 0.1 m and
0.11 m): tau = J(q)^T (-KP offset) - KD qdot, clipped to the actuators' [-1, 1]. With
KP = 40, KD = 0.06 it holds the fingertip within 2 cm of the target over the last 20 of 100
steps from 18 of reset seeds 0-19 (env return -8.6 on average, 4.7 of summed squared torque).
"""

from __future__ import annotations

import numpy as np

L1, L2 = 0.1, 0.11
KP, KD = 40.0, 0.06
#: Reached: the fingertip within this distance (m) of the target over the last `HOLD` steps.
REACHED = 0.02
HOLD = 20


def with_distance(env, obs) -> np.ndarray:  # noqa: ANN001
    """The state: the observation, then the fingertip's distance to the target (11 entries)."""
    o = np.asarray(obs, dtype=np.float64)
    return np.append(o, np.hypot(o[8], o[9]))


def jacobian_pd(state: np.ndarray) -> np.ndarray:
    """The reference torques."""
    s = np.asarray(state, dtype=np.float64)
    q1, q2 = np.arctan2(s[2], s[0]), np.arctan2(s[3], s[1])
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    jac = np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])
    tau = jac.T @ (-KP * s[8:10]) - KD * s[6:8]
    return np.clip(tau, -1.0, 1.0)


def reached(episode) -> bool:  # noqa: ANN001
    """The green light: the fingertip stayed within REACHED of the target over the last HOLD steps."""
    offsets = np.asarray(episode.states)[-HOLD:, 8:10]
    return bool(len(episode.states) >= HOLD and np.all(np.linalg.norm(offsets, axis=1) < REACHED))


def near_reward(states: np.ndarray) -> np.ndarray:
    """A state reward for EPIC: minus the fingertip's distance to the target."""
    return -np.linalg.norm(np.asarray(states, dtype=np.float64)[:, 8:10], axis=1)
