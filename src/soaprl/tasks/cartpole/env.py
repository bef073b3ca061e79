"""`soaprl/ContinuousCartPole-v0`: Barto's cart-pole with a continuous force."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.tasks.cartpole.physics import CartPoleParams, cartpole_step

DEFAULT_MAX_STEPS = 5000
#: The paper's teaching start states (first run, then second run).
PAPER_INIT_STATES = ((0.0, 0.0, 0.0, 0.01), (0.0, 0.0, 0.0, -0.6))


def check_state(state: Sequence[float] | np.ndarray, what: str = "state") -> np.ndarray:
    """A finite float64 4-vector, or a one-line [`SoaprlError`][soaprl.errors.SoaprlError]."""
    arr = np.asarray(state, dtype=np.float64).reshape(-1)
    if arr.shape != (4,):
        raise SoaprlError(f"{what} must have 4 entries (x, xdot, theta, thetadot), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise SoaprlError(f"{what} must be finite, got {arr.tolist()}")
    return arr


class ContinuousCartPoleEnv(gym.Env):
    """Cart-pole with Box action a in [-1, 1] and force F = force_mag * a.

    Reward is +1 for every step (the baseline: the return is the number of steps balanced).
    The episode terminates when a threshold is crossed and truncates at ``max_steps``.
    The initial state is ``init_state`` if given, otherwise uniform in [init_low, init_high].
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        params: CartPoleParams | None = None,
        *,
        max_steps: int = DEFAULT_MAX_STEPS,
        init_state: Sequence[float] | None = None,
        init_low: Sequence[float] = (-0.05, -0.05, -0.05, -0.05),
        init_high: Sequence[float] = (0.05, 0.05, 0.05, 0.05),
        render_mode: str | None = None,
        **param_overrides: float,
    ) -> None:
        base = params or CartPoleParams()
        self.params = CartPoleParams(**{**base.to_dict(), **param_overrides})
        if max_steps < 1:
            raise SoaprlError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = int(max_steps)
        self.init_state = None if init_state is None else check_state(init_state, "init_state")
        self.init_low = check_state(init_low, "init_low")
        self.init_high = check_state(init_high, "init_high")
        if np.any(self.init_low > self.init_high):
            raise SoaprlError("init_low must not exceed init_high")
        self.render_mode = render_mode
        self._param_array = self.params.as_array()
        # float64 observations: the policy, the recorded sessions and the compiled kernels
        # all see the exact simulator state.
        high = np.array(
            [self.params.x_threshold * 2, np.finfo(np.float64).max, self.params.theta_threshold * 2,
             np.finfo(np.float64).max]
        )
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self.state = np.zeros(4)
        self._next = np.zeros(4)
        self.steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"state": s0}`` overrides the start state once."""
        super().reset(seed=seed)
        if options and "state" in options:
            self.state = check_state(options["state"], "reset state")
        elif self.init_state is not None:
            self.state = self.init_state.copy()
        else:
            self.state = self.np_random.uniform(self.init_low, self.init_high)
        self.steps = 0
        return self.state.copy(), {"state": self.state.copy()}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply force ``force_mag * clip(action, -1, 1)`` for one time step."""
        a = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], -1.0, 1.0))
        if not np.isfinite(a):
            raise SoaprlError(f"action must be finite, got {action}")
        terminated = bool(cartpole_step(self.state, a, self._param_array, self._next))
        self.state, self._next = self._next, self.state
        self.steps += 1
        truncated = not terminated and self.steps >= self.max_steps
        return self.state.copy(), 1.0, terminated, truncated, {"state": self.state.copy()}

    def render(self) -> np.ndarray | None:
        """An RGB image of the cart and pole (rgb_array mode)."""
        if self.render_mode != "rgb_array":
            return None
        from soaprl.tasks.cartpole.render import draw_cartpole

        return draw_cartpole(self.state, self.params)
