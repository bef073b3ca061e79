"""The simulated cart-pole teacher: corrections toward an LQR controller."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import scipy.linalg

from soaprl.tasks.cartpole.physics import CartPoleParams, linearized_dynamics
from soaprl.teachers.base import ReferenceTeacher, TeacherNoise

#: LQR weights on (x, xdot, theta, thetadot) and on the action.
LQR_Q = (1.0, 1.0, 10.0, 1.0)
LQR_R = 1.0


def lqr_gain(params: CartPoleParams) -> np.ndarray:
    """Discrete LQR gain K (1 x 4) for the Euler-linearized cart-pole; a = -K s."""
    a, b = linearized_dynamics(params)
    q, r = np.diag(LQR_Q), np.array([[LQR_R]])
    p = scipy.linalg.solve_discrete_are(a, b, q, r)
    return np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)


class LQRController:
    """a_ref = clip(-K s, -1, 1)."""

    def __init__(self, params: CartPoleParams) -> None:
        self.gain = lqr_gain(params)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """Reference action for ``state``."""
        return np.clip(-(self.gain @ state), -1.0, 1.0)


def make_cartpole_teacher(
    noise: TeacherNoise, rng: np.random.Generator, env: gym.Env
) -> ReferenceTeacher:
    """LQR reference teacher; prefers the episode that balanced longer; done at the cap."""
    inner = env.unwrapped
    return ReferenceTeacher(
        LQRController(inner.params),
        noise,
        rng,
        outcome=lambda ep: ep.baseline_return,
        satisfied=lambda ep: ep.length >= inner.max_steps and not ep.terminated,
    )
