"""Shared test helpers: an RBF policy fitted to the LQR reference controller."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from soaprl.tasks.cartpole.features import cartpole_policy_features
from soaprl.tasks.cartpole.physics import CartPoleParams
from soaprl.tasks.cartpole.teacher import LQRController


@lru_cache(maxsize=1)
def lqr_theta() -> np.ndarray:
    """Least-squares fit of the 256-feature policy to LQR on states near upright."""
    spec = cartpole_policy_features()
    lqr = LQRController(CartPoleParams())
    rng = np.random.default_rng(0)
    states = rng.uniform([-1, -1, -0.15, -1], [1, 1, 0.15, 1], size=(4000, 4))
    actions = np.array([lqr(s)[0] for s in states])
    theta, *_ = np.linalg.lstsq(spec.batch(states), actions, rcond=None)
    return theta
