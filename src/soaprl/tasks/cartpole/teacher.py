"""The simulated cart-pole teacher: corrections toward an LQR controller, its preference criteria
and the model it anticipates with."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
import scipy.linalg

from soaprl.tasks.cartpole.physics import CartPoleParams, linearized_dynamics
from soaprl.teachers.base import ReferenceTeacher, TeacherNoise
from soaprl.trajectory import Episode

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


def steadiness(states: np.ndarray, params: CartPoleParams) -> float:
    """Mean over an episode of (theta / theta_max)^2 + (x / x_max)^2 (0: still, upright, centred).

    Both terms are scaled by the failure thresholds (12 deg, 2.4 m), so each is 1 at the edge
    and neither unit dominates. It does not count steps: a long episode that drifts far scores
    worse than a short, calm one.
    """
    s = np.asarray(states, dtype=np.float64)
    return float(np.mean((s[:, 2] / params.theta_threshold) ** 2 + (s[:, 0] / params.x_threshold) ** 2))


def preference_criteria(params: CartPoleParams) -> dict[str, Callable[[Episode], float]]:
    """The cart-pole teacher's preference criteria by name (higher is better).

    ``steps``: steps balanced (the default, and the RL studies' evaluation measure);
    ``steady``: how steady the episode looked, -`steadiness`, which the evaluation does
    not measure, so SOAP is not fit to rankings by the measure it is compared with.
    """
    return {
        "steps": lambda ep: ep.baseline_return,
        "steady": lambda ep: -steadiness(ep.states, params),
    }


class LinearizedModel:
    """The anticipating teacher's model: the Euler step linearized at upright, s' = A s + B a."""

    def __init__(self, params: CartPoleParams) -> None:
        self.a, self.b = linearized_dynamics(params)

    def __call__(self, state: np.ndarray, actions: Sequence[np.ndarray]) -> np.ndarray:
        """The state after applying ``actions`` in turn from ``state``."""
        s = np.asarray(state, dtype=np.float64)
        for action in actions:
            s = self.a @ s + self.b @ np.atleast_1d(action)
        return s


def make_cartpole_teacher(
    noise: TeacherNoise, rng: np.random.Generator, env: gym.Env
) -> ReferenceTeacher:
    """LQR reference teacher; prefers by ``noise.criterion`` (default: steps); done at the cap.

    It can anticipate (``noise.anticipate``) with `LinearizedModel` of the env's own
    masses: a model, not the simulator, so its predictions carry the linearization's error.
    """
    inner = env.unwrapped
    criteria = preference_criteria(inner.params)
    return ReferenceTeacher(
        LQRController(inner.params),
        noise,
        rng,
        outcome=criteria["steps"],
        satisfied=lambda ep: ep.length >= inner.max_steps and not ep.terminated,
        criteria=criteria,
        predict=LinearizedModel(inner.params),
    )
