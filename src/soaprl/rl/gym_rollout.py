"""The generic rollout: one episode of a linear RBF policy on any gymnasium env per call.

Implements the `Rollout` protocol for every task without a
compiled rollout of its own. Each step is one call into gymnasium (``env.step``) and one into
compiled code (`policy_reward_step`): the policy's and the reward's RBF features
(`soaprl.features.rbf_periodic_into`, the same kernel as ``RBFSpec.__call__``), the
action a = clip(theta . f(s), -1, 1) mapped onto the env's Box bounds, the learned reward
r(s) = w . phi(s) of the state the action is taken in, and the state written into a
preallocated buffer. soaprl allocates no arrays per step (the env allocates what it returns).

Episodes are deterministic functions of theta: every episode resets with the same seed
(the task's ``reset_seed``), then the start hook puts the env into the fixed start state, if
the task has one. An episode ends at the step cap, or when the env terminates or truncates.
``terminated`` in the outcome is the task's failure test (default: the env terminated it),
which is what RL restarts look at; ``env_return`` is the env's own return and ``ret`` the
return under the optimized reward (the env's own when none is given).

For tasks made by [`soaprl.gym_task.gym_task`][soaprl.gym_task.gym_task] (task files) the rollout steps the
underlying env directly with the task's state function and action scaling; for any other
task it steps ``task.make_env(...)`` as it is, with the observation as the state.

The action array handed to ``env.step`` is reused from step to step: an env that keeps a
reference to it (rather than its value) would see it change.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from numba import njit

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, features_into
from soaprl.gym_task import GymTaskEnv
from soaprl.objectives.reward import LinearReward
from soaprl.rl.rollout import EpisodeOutcome
from soaprl.task import Task, TaskLike, get_task
from soaprl.trajectory import Episode


@njit(cache=True, error_model="numpy")
def policy_reward_step(state, t, states, p_dims, p_centers, p_counts, p_widths, p_periods,  # noqa: ANN001
                       p_normalized, p_additive, f, theta, mid, half, action,
                       r_dims, r_centers, r_counts, r_widths, r_periods, r_normalized, r_additive,
                       phi, w, xa, phi_sum):
    """One step's compiled part; returns r(s) (0 without ``w``), NaN for a non-finite state.

    Writes the env action mid + half * clip(theta . f(s), -1, 1) into ``action`` and the
    state into row ``t`` of ``states``. An empty ``w`` means no learned reward; a reward on
    the policy's own grid passes an empty ``r_dims`` and reuses f. A non-empty ``phi_sum``
    (a reward with an ensemble) gets the step's reward features added: the members' returns
    are their weights times the episode's sum.
    """
    n = states.shape[1]
    if state.shape[0] != n:
        return np.nan
    for i in range(n):
        v = state[i]
        if not np.isfinite(v):
            return np.nan
        states[t, i] = v
    row = states[t]
    features_into(row, p_dims, p_centers, p_counts, p_widths, p_periods, p_normalized, p_additive, f)
    nf = f.shape[0]
    for k in range(action.shape[0]):
        acc = 0.0
        base = k * nf
        for j in range(nf):
            acc += theta[base + j] * f[j]
        if acc > 1.0:
            acc = 1.0
        elif acc < -1.0:
            acc = -1.0
        action[k] = mid[k] + half[k] * acc
    if w.shape[0] == 0:
        return 0.0
    if r_dims.shape[0] == 0:
        feats = f
    else:
        x = row
        if xa.shape[0] > n:
            # Features that read the action: [s, a], a in the policy's [-1, 1] units.
            for i in range(n):
                xa[i] = row[i]
            for k in range(action.shape[0]):
                xa[n + k] = (action[k] - mid[k]) / half[k]
            x = xa
        features_into(x, r_dims, r_centers, r_counts, r_widths, r_periods, r_normalized,
                      r_additive, phi)
        feats = phi
    r = 0.0
    for j in range(w.shape[0]):
        r += w[j] * feats[j]
    for j in range(phi_sum.shape[0]):
        phi_sum[j] += feats[j]
    return r


def _grid(spec: RBFSpec) -> tuple[Any, ...]:
    dims, centers, counts, widths = spec.kernel_arrays()
    return dims, centers, counts, widths, spec.periods_array(), spec.normalized, spec.additive


_NO_GRID = (np.zeros(0, dtype=np.int64), np.zeros((0, 1)), np.zeros(0, dtype=np.int64),
            np.zeros(0), np.zeros(0), True, False)


class GymRollout:
    """Episodes of flat linear-policy weights on a task's gymnasium env (see the module doc)."""

    def __init__(
        self,
        task: TaskLike,
        env_options: Mapping[str, Any] | None = None,
        *,
        reward: LinearReward | None = None,
        max_steps: int | None = None,
        reset_seed: int | None = None,
    ) -> None:
        self.task: Task = get_task(task)
        options = {**self.task.default_env_options, **dict(env_options or {})}
        try:
            self.env = self.task.make_env(**options)
        except TypeError as exc:
            raise SoaprlError(f"bad env options for {self.task.name}: {exc}") from None
        self.policy_spec = self.task.policy_features()
        if isinstance(self.env, GymTaskEnv):
            # Step the env underneath: the task's action scaling and state run here instead.
            self._inner: gym.Env = self.env.env
            binding = self.env.binding
            self._mid, self._half = binding.mid, binding.half
            self._state_fn = binding.state
            self._failure = binding.failure
            self._seed = self.env.reset_seed if reset_seed is None else int(reset_seed)
            state_size = binding.state_size
        else:
            self._inner = self.env
            space = self.env.action_space
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise SoaprlError(f"task {self.task.name}: COACH needs a continuous Box action space")
            n = space.shape[0]
            self._mid, self._half = np.zeros(n), np.ones(n)
            self._state_fn = None
            self._failure = None
            self._seed = 0 if reset_seed is None else int(reset_seed)
            state_size = self.policy_spec.state_size
        if self.policy_spec.state_size != state_size:
            raise SoaprlError(f"task {self.task.name}: the policy features are over "
                              f"{self.policy_spec.state_size} state entries, the env's state has "
                              f"{state_size}")
        self.action_dim = int(self._mid.shape[0])
        cap = self.task.max_steps
        if max_steps is not None:
            cap = int(max_steps) if cap is None else min(int(max_steps), cap)
        if cap is None:
            raise SoaprlError(f"task {self.task.name}: no step cap; give max_steps")
        self.max_steps = int(cap)
        self.reward = reward
        if reward is not None:
            reward.check_task(self.task.name, self.task.reward_features(),
                              task_hash=self.task.source_hash)
            if reward.spec.state_size != state_size:
                raise SoaprlError("the reward's features do not fit the task's state")
        self._p = _grid(self.policy_spec)
        if reward is None:
            self._r, self._w = _NO_GRID, np.zeros(0)
            self.return_offset = 0.0
        else:
            self._r = _NO_GRID if reward.spec.same_as(self.policy_spec) else _grid(reward.spec)
            # An absorbing end runs as shifted per-step weights plus a constant (LinearReward.step_weights).
            w, self.return_offset = reward.step_weights(self.max_steps)
            self._w = np.ascontiguousarray(w, dtype=np.float64)
        self._f = np.zeros(self.policy_spec.n_features)
        self._phi = np.zeros(reward.spec.n_features if reward is not None else 0)
        self._states = np.zeros((self.max_steps, state_size))
        reads_action = reward is not None and reward.spec.action_size > 0
        if reads_action and reward.spec.action_size != self.action_dim:
            raise SoaprlError(f"the reward's features read {reward.spec.action_size} action entries, "
                              f"the env acts in {self.action_dim}")
        self._xa = np.zeros(state_size + (self.action_dim if reads_action else 0))
        # An ensemble: the members' per-step weights and constants (as step_weights gives the
        # reward's own), applied to each episode's feature sum.
        if reward is not None and reward.ensemble is not None:
            self._members = reward.member_step_weights(self.max_steps)
            self._phi_sum = np.zeros(reward.spec.n_features)
        else:
            self._members = None
            self._phi_sum = np.zeros(0)
        # float64 whatever the env's action dtype: Box envs read the values, and converting
        # would allocate every step.
        self._action = np.zeros(self.action_dim)

    @property
    def n_params(self) -> int:
        """Length of the flat policy weights: action_dim x policy features (row-major)."""
        return self.action_dim * self.policy_spec.n_features

    def reset(self) -> Any:
        """Reset the env to the episode start (fixed seed, then the start hook); the observation."""
        if isinstance(self.env, GymTaskEnv):
            obs, _ = self._inner.reset(seed=self._seed)
            return self.env.binding.start(self._inner, self.env.init_state, obs)
        obs, _ = self._inner.reset(seed=self._seed)
        return obs

    def run(self, theta: np.ndarray, *, record: bool = False) -> EpisodeOutcome:
        """One episode of the policy ``theta`` (flat, `n_params` long)."""
        theta = np.ascontiguousarray(theta, dtype=np.float64).reshape(-1)
        if theta.shape[0] != self.n_params:
            raise SoaprlError(f"the policy has {theta.shape[0]} weights, this rollout needs {self.n_params}")
        p_dims, p_centers, p_counts, p_widths, p_periods, p_norm, p_add = self._p
        r_dims, r_centers, r_counts, r_widths, r_periods, r_norm, r_add = self._r
        inner, step = self._inner, self._inner.step
        state_fn, states, f, phi, w = self._state_fn, self._states, self._f, self._phi, self._w
        xa = self._xa
        mid, half, action = self._mid, self._half, self._action
        phi_sum = self._phi_sum
        phi_sum[:] = 0.0
        obs = self.reset()
        learned = 0.0
        env_return = 0.0
        terminated = False
        t = 0
        while True:
            s = obs if state_fn is None else np.asarray(state_fn(inner, obs), dtype=np.float64)
            r = policy_reward_step(s, t, states, p_dims, p_centers, p_counts, p_widths, p_periods,
                                   p_norm, p_add, f, theta, mid, half, action,
                                   r_dims, r_centers, r_counts, r_widths, r_periods, r_norm, r_add,
                                   phi, w, xa, phi_sum)
            if r != r:  # NaN: the state does not fit or is not finite
                self._bad_state(s, t)
            learned += r
            obs, env_r, terminated, truncated, _ = step(action)
            env_return += float(env_r)
            t += 1
            if terminated or truncated or t >= self.max_steps:
                break
        failed = bool(terminated)
        if self._failure is not None:
            failed = bool(self._failure(self._episode(t, env_return, bool(terminated))))
        ret = learned + self.return_offset if self.reward is not None else env_return
        members = None
        if self._members is not None:
            weights, offsets = self._members
            members = weights @ phi_sum + offsets
        return EpisodeOutcome(
            steps=t,
            ret=float(ret),
            terminated=failed,
            env_return=float(env_return),
            states=states[:t].copy() if record else None,
            member_returns=members,
        )

    def _bad_state(self, s: Any, t: int) -> None:
        shape = np.shape(s)
        if shape != (self._states.shape[1],):
            raise SoaprlError(f"task {self.task.name}: step {t} gave a state of shape {shape}, "
                              f"the features expect ({self._states.shape[1]},)")
        raise SoaprlError(f"task {self.task.name}: the env produced a non-finite state at step "
                          f"{t}: {np.asarray(s).tolist()}")

    def _episode(self, t: int, env_return: float, terminated: bool) -> Episode:
        # What the task's failure test reads: the visited states and the env's verdict.
        zeros = np.zeros((t, self.action_dim))
        return Episode(index=0, states=self._states[:t].copy(), actions=zeros,
                       corrections=zeros.astype(np.int8), baseline_return=env_return,
                       terminated=terminated)

    def close(self) -> None:
        """Close the env."""
        self.env.close()
