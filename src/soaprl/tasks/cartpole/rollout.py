"""`CartPoleRollout`: one compiled cart-pole episode per call, for a given scenario and reward."""

from __future__ import annotations

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.rl.grid_kernels import REWARD_BASELINE, REWARD_LINEAR
from soaprl.rl.rollout import EpisodeOutcome, kernel_grid
from soaprl.tasks.cartpole.env import DEFAULT_MAX_STEPS, check_state
from soaprl.tasks.cartpole.features import cartpole_policy_features
from soaprl.tasks.cartpole.kernels import cartpole_episode, cartpole_episode_4x4
from soaprl.tasks.cartpole.physics import CartPoleParams


class CartPoleRollout:
    """Runs cart-pole episodes of a linear RBF policy through `cartpole_episode`.

    ``reward=None`` is the baseline (+1 per step). The kernel's arrays are built once here,
    so a call costs only the episode itself.
    """

    def __init__(
        self,
        params: CartPoleParams,
        init_state: np.ndarray | tuple[float, ...],
        *,
        policy_spec: RBFSpec | None = None,
        reward: LinearReward | None = None,
        max_steps: int = DEFAULT_MAX_STEPS,
        generic: bool = False,
    ) -> None:
        if max_steps < 1:
            raise SoaprlError(f"max_steps must be >= 1, got {max_steps}")
        self.params = params
        self.init_state = check_state(init_state, "initial state")
        self.policy_spec = policy_spec or cartpole_policy_features()
        if self.policy_spec.state_size != 4:
            raise SoaprlError("the cart-pole policy features must be over a 4-entry state")
        self.reward = reward
        self.max_steps = int(max_steps)
        self._params = params.as_array()
        self._p = kernel_grid(self.policy_spec)
        if reward is None:
            self._kind = REWARD_BASELINE
            self._w = np.zeros(1)
            self.return_offset = 0.0
            self._r = self._p
            self._shared = True
        else:
            if reward.spec.state_size != 4:
                raise SoaprlError("the cart-pole reward features must be over a 4-entry state")
            self._kind = REWARD_LINEAR
            # An absorbing end runs as shifted per-step weights plus a constant (LinearReward.step_weights).
            w, self.return_offset = reward.step_weights(self.max_steps)
            self._w = np.ascontiguousarray(w, dtype=np.float64)
            self._r = kernel_grid(reward.spec)
            self._shared = reward.spec.same_as(self.policy_spec)
        self._no_record = np.empty((0, 4))
        # The cart-pole's own grid (4 x 4 x 4 x 4, even centers, normalized) has a kernel with
        # literal loop bounds; ``generic=True`` forces the general one (tests compare both).
        self.specialized = (
            not generic
            and self.policy_spec.normalized
            and self.policy_spec.counts == (4, 4, 4, 4)
            and bool(np.all(self._p[4][:, 0] > 0))
        )

    @property
    def n_params(self) -> int:
        """Length of the flat policy weight vector (one action dimension)."""
        return self.policy_spec.n_features

    def run(self, theta: np.ndarray, *, record: bool = False) -> EpisodeOutcome:
        """One episode of a = clip(theta . f(s), -1, 1) from the scenario's initial state."""
        theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(-1)
        if theta.shape[0] != self.n_params:
            raise SoaprlError(
                f"policy weights have {theta.shape[0]} entries, the features {self.n_params}"
            )
        out = np.empty((self.max_steps, 4)) if record else self._no_record
        r_normalized = self.reward.spec.normalized if self.reward is not None else True
        if self.specialized:
            dims, centers, _, inv_widths, steps_ = self._p
            steps, ret, failed = cartpole_episode_4x4(
                self.init_state, self._params, theta, dims, centers, inv_widths, steps_,
                self._kind, self._w, *self._r, r_normalized, self._shared, self.max_steps, out,
            )
        else:
            steps, ret, failed = cartpole_episode(
                self.init_state, self._params, theta, *self._p, self.policy_spec.normalized,
                self._kind, self._w, *self._r, r_normalized, self._shared, self.max_steps, out,
            )
        states = out[:steps].copy() if record else None
        return EpisodeOutcome(int(steps), float(ret) + self.return_offset, bool(failed), states=states)


def make_cartpole_rollout(
    env_options: dict | None = None,
    reward: LinearReward | None = None,
    max_steps: int | None = None,
    policy_spec: RBFSpec | None = None,
    generic: bool = False,
) -> CartPoleRollout:
    """The task's `RolloutFactory`: env options as for the env itself."""
    options = dict(env_options or {})
    init_state = options.pop("init_state", None)
    if init_state is None:
        raise SoaprlError("the compiled cart-pole rollout needs a fixed init_state")
    cap = options.pop("max_steps", None)
    try:
        params = CartPoleParams(**options)
    except TypeError as exc:
        raise SoaprlError(f"bad cart-pole option: {exc}") from None
    steps = int(max_steps if max_steps is not None else cap if cap is not None else DEFAULT_MAX_STEPS)
    return CartPoleRollout(params, init_state, policy_spec=policy_spec, reward=reward, max_steps=steps,
                           generic=generic)
