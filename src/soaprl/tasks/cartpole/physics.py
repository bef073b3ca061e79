"""Cart-pole dynamics (Barto, Sutton & Anderson 1983), written once for the env and the kernels.

The step is a numba function, so the gymnasium env and the compiled RL rollouts call the very
same code; ``cartpole_step.py_func`` is its plain-Python twin that tests compare against.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError

#: Order of the entries of `CartPoleParams.as_array`, the layout the kernels read.
PARAM_FIELDS = (
    "gravity",
    "masscart",
    "masspole",
    "half_length",
    "force_mag",
    "tau",
    "x_threshold",
    "theta_threshold",
)


@dataclass(frozen=True)
class CartPoleParams:
    """Physical constants of the cart-pole; defaults are gymnasium's CartPole-v1."""

    gravity: float = 9.8
    """Gravitational acceleration (m/s^2)."""
    masscart: float = 1.0
    """Cart mass (kg)."""
    masspole: float = 0.1
    """Pole mass (kg)."""
    half_length: float = 0.5
    """Half the pole's length (m)."""
    force_mag: float = 10.0
    """Force (N) applied at action a = 1; F = force_mag * a."""
    tau: float = 0.02
    """Time step of the explicit Euler integration (s)."""
    x_threshold: float = 2.4
    """The episode fails when |x| exceeds this (m)."""
    theta_threshold: float = 12 * 2 * math.pi / 360
    """The episode fails when |theta| exceeds this (rad)."""

    def __post_init__(self) -> None:
        for name in PARAM_FIELDS:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise SoaprlError(f"cart-pole parameter {name} must be finite, got {value}")
            if name != "gravity" and value <= 0:
                raise SoaprlError(f"cart-pole parameter {name} must be positive, got {value}")

    def as_array(self) -> np.ndarray:
        """The parameters as a float64 vector in `PARAM_FIELDS` order (kernel layout)."""
        return np.array([getattr(self, name) for name in PARAM_FIELDS], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        """JSON-ready dict."""
        return asdict(self)

    def scaled(self, **factors: float) -> CartPoleParams:
        """A copy with some parameters multiplied, e.g. ``scaled(masspole=2.0)``."""
        values = self.to_dict()
        for name, factor in factors.items():
            values[name] *= factor
        return CartPoleParams(**values)


@njit(cache=True)
def cartpole_step(state: np.ndarray, action: float, params: np.ndarray, out: np.ndarray) -> bool:
    """Advance ``state`` one Euler step under force ``params[4] * action`` into ``out``.

    Returns True when the new state is outside the thresholds (the episode fails). The
    arithmetic follows gymnasium's CartPole-v1 line for line so that a = +1/-1 matches it.
    """
    gravity = params[0]
    masscart = params[1]
    masspole = params[2]
    length = params[3]
    force = params[4] * action
    tau = params[5]
    total_mass = masspole + masscart
    polemass_length = masspole * length
    x = state[0]
    x_dot = state[1]
    theta = state[2]
    theta_dot = state[3]
    costheta = math.cos(theta)
    sintheta = math.sin(theta)
    temp = (force + polemass_length * theta_dot * theta_dot * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (4.0 / 3.0 - masspole * costheta * costheta / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    out[0] = x + tau * x_dot
    out[1] = x_dot + tau * xacc
    out[2] = theta + tau * theta_dot
    out[3] = theta_dot + tau * thetaacc
    return (
        out[0] < -params[6] or out[0] > params[6] or out[2] < -params[7] or out[2] > params[7]
    )


def linearized_dynamics(params: CartPoleParams) -> tuple[np.ndarray, np.ndarray]:
    """Discrete-time (A, B) of the Euler step linearized at the upright state, input a.

    Used by the LQR reference teacher; B is per unit action (force = force_mag * a).
    """
    mc, mp, ell, g, tau = (
        params.masscart,
        params.masspole,
        params.half_length,
        params.gravity,
        params.tau,
    )
    total = mc + mp
    denom = ell * (4.0 / 3.0 - mp / total)
    # thetaacc = (g theta - F/total) / denom ; xacc = F/total - mp ell thetaacc / total
    a_tt = g / denom
    b_t = -1.0 / (total * denom)
    a_xt = -mp * ell * a_tt / total
    b_x = 1.0 / total - mp * ell * b_t / total
    a_c = np.array([[0, 1, 0, 0], [0, 0, a_xt, 0], [0, 0, 0, 1], [0, 0, a_tt, 0]], dtype=float)
    b_c = np.array([[0], [b_x], [0], [b_t]], dtype=float) * params.force_mag
    return np.eye(4) + tau * a_c, tau * b_c
