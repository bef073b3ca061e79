"""Pendulum-v1 for soaprl: the state, the hanging start, the reference controller, the tests.

The pendulum is a rod of mass m and length l on a motor with |torque| <= 2, so it cannot lift
itself straight up (gravity's torque reaches m g l / 2 = 5): it must swing up by pumping
energy, then balance. The state soaprl sees is (theta, thetadot), theta = 0 upright, from
the observation (cos theta, sin theta, thetadot).
"""

from __future__ import annotations

import numpy as np

MAX_TORQUE = 2.0
G, M, L = 10.0, 1.0, 1.0
INERTIA = M * L * L / 3.0
E_TOP = M * G * L / 2.0  # energy at rest upright (zero at the pivot's height)
HANGING = (np.pi, 0.0)
#: Balanced: |theta| below this (rad) for every one of the last BALANCE_STEPS steps.
BALANCE_ANGLE = 0.3
BALANCE_STEPS = 50
MAX_CORRECTED = 0.1
#: PD gains of the balance; switch from pumping to balancing within CATCH_ANGLE of upright.
KP, KD = 10.0, 2.0
CATCH_ANGLE = 0.6
PUMP_GAIN = 1.0


def angle_state(env, obs: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """(theta, thetadot) from the observation (cos theta, sin theta, thetadot)."""
    return np.array([np.arctan2(obs[1], obs[0]), obs[2]])


def hang(env, state: np.ndarray) -> np.ndarray:  # noqa: ANN001
    """Start hook: put the pendulum at (theta, thetadot) = ``state``; the observation there."""
    theta, thetadot = float(state[0]), float(state[1])
    env.unwrapped.state = np.array([theta, thetadot])
    return np.array([np.cos(theta), np.sin(theta), thetadot], dtype=np.float32)


def energy(theta: float, thetadot: float) -> float:
    """Mechanical energy of the rod (E_TOP upright at rest, -E_TOP hanging at rest)."""
    return 0.5 * INERTIA * thetadot**2 + E_TOP * np.cos(theta)


def swing_up(state: np.ndarray) -> np.ndarray:
    """Reference torque: energy pumping far from upright, PD balance near it.

    dE/dt = thetadot * u, so u = k (E_top - E) thetadot (saturated) drives the energy to the
    upright value; within CATCH_ANGLE of upright a PD law holds the rod there.
    """
    theta, thetadot = float(state[0]), float(state[1])
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    if abs(theta) < CATCH_ANGLE:
        u = -KP * theta - KD * thetadot
    else:
        gap = E_TOP - energy(theta, thetadot)
        u = PUMP_GAIN * gap * (thetadot if abs(thetadot) > 1e-3 else 1.0)
    return np.array([np.clip(u, -MAX_TORQUE, MAX_TORQUE)])


def balanced(episode) -> bool:  # noqa: ANN001
    """The green light: upright (|theta| < BALANCE_ANGLE) over the last BALANCE_STEPS steps,
    with the teacher correcting at most MAX_CORRECTED of the episode's steps (so the policy
    swung up by itself, not pushed up by the corrections)."""
    theta = np.asarray(episode.states)[:, 0]
    tail = theta[-BALANCE_STEPS:]
    corrected = np.count_nonzero(np.asarray(episode.corrections)) / max(1, episode.length)
    return (len(tail) == BALANCE_STEPS and bool(np.all(np.abs(tail) < BALANCE_ANGLE))
            and corrected <= MAX_CORRECTED)


def upright_reward(states: np.ndarray) -> np.ndarray:
    """The env's own reward as a state function (without the small torque cost), for EPIC."""
    theta = (states[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return -(theta**2 + 0.1 * states[:, 1] ** 2)
