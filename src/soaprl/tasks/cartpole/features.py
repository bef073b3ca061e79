"""The cart-pole's features: one 4x4x4x4 normalized RBF grid for the policy and the reward."""

from __future__ import annotations

from soaprl.features import RBFSpec


def cartpole_policy_features() -> RBFSpec:
    """The 4x4x4x4 normalized grid (256 features) over (x, xdot, theta, thetadot)."""
    return RBFSpec.grid(
        dims=(0, 1, 2, 3),
        lows=(-1.5, -2.0, -0.2, -2.0),
        highs=(1.5, 2.0, 0.2, 2.0),
        counts=(4, 4, 4, 4),
        state_size=4,
        names=("x", "xdot", "theta", "thetadot"),
    )


def cartpole_reward_features() -> RBFSpec:
    """Reward features of the cart-pole: the same grid over the full state."""
    return cartpole_policy_features()
