"""Comparing rewards: EPIC distance and the rank correlation of episode returns.

EPIC (Gleave et al. 2021, "Quantifying differences in reward functions"): canonicalize
each reward, which removes potential shaping,

    C(R)(s, s') = R(s, s') + gamma E[R(s', S')] - E[R(s, S')] - gamma E[R(S, S')],

with S, S' drawn independently from a state distribution D_S, then take the Pearson
distance sqrt((1 - rho) / 2) of the two canonical rewards over transitions (s, s') ~ D.
It is 0 for rewards equal up to positive scaling and shaping, 1 for a reward and its
negation. The rewards here ignore the action, so A drops out of the expectations.

A state reward r(s) is read as R(s, s') = r(s), the reward of the state the step starts
in. Its canonical form is then gamma (r(s') - E r(S)), so for two state rewards EPIC is the
Pearson distance of r_a and r_b over the next states of D, whatever gamma > 0 is; the code
uses that closed form for state rewards and the Monte Carlo expectations above for
transition rewards (`TransitionReward`, e.g. a shaped reward).

The engineered cart-pole reward is +1 per step while the pole is up. As a state reward it
is the indicator of the non-failed box (|x| <= 2.4, |theta| <= 12 deg); on recorded episodes
(which only hold non-failed states) its return is the episode length. On states inside the
box it is constant and EPIC is undefined, so the cart-pole's documented distribution is
uniform over twice the failure box (x in +-4.8 m, theta in +-24 deg; velocities in +-3):
a quarter of it is alive. The visual-servo baseline (eq. 8) is -100 sqrt(x^2 + y^2) of the
target's image position; its distribution is uniform over the image.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.task import ReferenceReward

StateReward = Callable[[np.ndarray], np.ndarray]
"""r(states): (n, state_size) -> (n,) rewards."""
StateMask = Callable[[np.ndarray], np.ndarray]
"""terminal(states): (n, state_size) -> (n,) bools."""


@dataclass(frozen=True)
class TransitionReward:
    """A reward of the transition, R(s, s'), batched: ((n, d), (n, d)) -> (n,)."""

    fn: Callable[[np.ndarray, np.ndarray], np.ndarray]
    """The reward function."""

    def __call__(self, states: np.ndarray, next_states: np.ndarray) -> np.ndarray:
        """R for each row pair."""
        return np.asarray(self.fn(states, next_states), dtype=np.float64)


AnyReward = LinearReward | TransitionReward | StateReward


def as_state_reward(reward: LinearReward | StateReward,
                    terminal: StateMask | None = None) -> StateReward:
    """A batched r(states) for a LinearReward or a batched callable.

    A LinearReward with an absorbing end pays scale * w_abs on the states ``terminal`` marks
    (the episode has ended there: it sits in the absorbing state), w . phi(s) elsewhere.
    """
    if isinstance(reward, LinearReward):
        if not reward.absorbing or terminal is None:
            return reward.batch
        lin, w_abs = reward, reward.scale * float(reward.w_abs)

        def absorbed(states: np.ndarray) -> np.ndarray:
            return np.where(np.asarray(terminal(states), dtype=bool), w_abs, lin.batch(states))

        return absorbed
    if isinstance(reward, TransitionReward):
        raise SoaprlError("a transition reward R(s, s') has no per-state return")
    return reward


def pearson_distance(x: np.ndarray, y: np.ndarray) -> float:
    """sqrt((1 - rho) / 2) of two samples; a constant sample has no correlation."""
    x = np.asarray(x, dtype=np.float64) - np.mean(x)
    y = np.asarray(y, dtype=np.float64) - np.mean(y)
    nx, ny = float(np.linalg.norm(x)), float(np.linalg.norm(y))
    # A reward that is constant over D (up to round-off) canonicalizes to zero.
    if nx <= 1e-12 * max(1.0, np.sqrt(x.size)) or ny <= 1e-12 * max(1.0, np.sqrt(y.size)):
        raise SoaprlError(
            "a reward is constant over the state distribution; EPIC is undefined there"
        )
    rho = float(np.clip(x @ y / (nx * ny), -1.0, 1.0))
    return float(np.sqrt((1.0 - rho) / 2.0))


def canonicalize(
    reward: AnyReward,
    states: np.ndarray,
    next_states: np.ndarray,
    canon_states: np.ndarray,
    gamma: float,
    terminal: StateMask | None = None,
) -> np.ndarray:
    """C(R)(s, s') for each transition, expectations over ``canon_states``."""
    if not isinstance(reward, TransitionReward):
        r = as_state_reward(reward, terminal)
        return gamma * (r(next_states) - float(np.mean(r(canon_states))))
    n, m = states.shape[0], canon_states.shape[0]

    def mean_over_canon(first: np.ndarray) -> np.ndarray:
        # E over S' of R(first_i, S'), as one (rows x m) batch.
        rows = np.repeat(first, m, axis=0)
        cols = np.tile(canon_states, (first.shape[0], 1))
        return reward(rows, cols).reshape(first.shape[0], m).mean(axis=1)

    direct = reward(states, next_states)
    ahead = mean_over_canon(next_states)
    here = mean_over_canon(states)
    overall = float(mean_over_canon(canon_states).mean())
    out = direct + gamma * ahead - here - gamma * overall
    assert out.shape == (n,)
    return out


def epic_distance(
    reward_a: AnyReward,
    reward_b: AnyReward,
    states: np.ndarray,
    *,
    next_states: np.ndarray | None = None,
    canon_states: np.ndarray | None = None,
    gamma: float = 0.99,
    terminal: StateMask | None = None,
) -> float:
    """EPIC distance in [0, 1] over transitions (states[i], next_states[i]).

    ``terminal`` marks states where an episode has ended: a reward with an absorbing end pays
    its absorbing weight there (`as_state_reward`).

    Without ``next_states`` the transitions pair each state with the next row of
    ``states`` (independent pairs when the rows are independent draws); without
    ``canon_states`` the canonicalization draws S, S' from ``states`` too.
    """
    states = _check_states(states, "states")
    if next_states is None:
        next_states = np.roll(states, -1, axis=0)
    next_states = _check_states(next_states, "next_states")
    if next_states.shape != states.shape:
        raise SoaprlError("states and next_states must have the same shape")
    canon = states if canon_states is None else _check_states(canon_states, "canon_states")
    if not 0.0 < gamma <= 1.0:
        raise SoaprlError(f"EPIC gamma must be in (0, 1], got {gamma}")
    ca = canonicalize(reward_a, states, next_states, canon, gamma, terminal)
    cb = canonicalize(reward_b, states, next_states, canon, gamma, terminal)
    return pearson_distance(ca, cb)


def episode_returns(reward: LinearReward | StateReward, rollouts: Sequence[np.ndarray]) -> np.ndarray:
    """The return (sum of r over the states) of each rollout; an absorbing end pads each to its horizon."""
    if isinstance(reward, LinearReward):
        return np.array([reward.episode_return(np.asarray(s, dtype=np.float64)) for s in rollouts])
    r = as_state_reward(reward)
    return np.array([float(np.sum(r(np.asarray(s, dtype=np.float64)))) for s in rollouts])


def return_rank_correlation(
    reward_a: LinearReward | StateReward,
    reward_b: LinearReward | StateReward,
    rollouts: Sequence[np.ndarray],
) -> float:
    """Spearman's rho between the rollouts' returns under the two rewards (ties averaged)."""
    if len(rollouts) < 3:
        raise SoaprlError(f"a rank correlation needs at least 3 rollouts, got {len(rollouts)}")
    return rank_correlation(episode_returns(reward_a, rollouts), episode_returns(reward_b, rollouts))


def rank_correlation(returns_a: np.ndarray, returns_b: np.ndarray) -> float:
    """Spearman's rho of two return vectors; refuses a constant one (rho undefined)."""
    from scipy.stats import spearmanr  # scipy.stats takes ~1 s to import: only when needed

    a, b = np.asarray(returns_a, dtype=np.float64), np.asarray(returns_b, dtype=np.float64)
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        raise SoaprlError("all rollouts have the same return under one reward; rho undefined")
    return float(spearmanr(a, b).statistic)


def baseline_for(task: str) -> ReferenceReward:
    """The engineered reward of ``task`` (from its [`Task`][soaprl.task.Task]), or a one-line error."""
    from soaprl.task import get_task

    ref = get_task(task).reference_reward
    if ref is None:
        raise SoaprlError(f"task {task!r} declares no engineered reference reward")
    return ref


def epic_to_baseline(
    reward: LinearReward, rng: np.random.Generator, n_states: int = 20000
) -> float:
    """EPIC distance of ``reward`` to its task's engineered reward over the task's states."""
    base = baseline_for(reward.task)
    states = base.states(rng, n_states)
    return epic_distance(reward, base.reward, states, terminal=base.terminal)


def _check_states(states: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < 2:
        raise SoaprlError(f"{what} must be an (n >= 2, state_size) array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SoaprlError(f"{what} hold NaN or inf")
    return arr
