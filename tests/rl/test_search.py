"""Policy search: return transform, PoWER/CEM learning on small budgets, restarts."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.rl.search import (
    CEM,
    PolicySearch,
    Power,
    PowerConfig,
    RestartConfig,
    Restarting,
    make_search,
    return_weights,
)
from soaprl.rl.training import TrainConfig, run_training
from soaprl.tasks.cartpole.features import cartpole_reward_features


def test_return_weights_are_positive_and_shift_scale_invariant() -> None:
    r = np.array([-50.0, -10.0, 3.0, 7.0])
    for transform in ("exp", "shift"):
        u = return_weights(r, transform, 3.0)
        assert np.all(u > 0) and np.argmax(u) == 3 and np.argmin(u) == 0
        np.testing.assert_allclose(u, return_weights(4.0 * r - 1000.0, transform, 3.0))
    assert np.all(return_weights(np.full(5, -2.0), "exp", 3.0) == 1.0)
    with pytest.raises(SoaprlError):
        return_weights(r, "softmax", 1.0)


def test_power_update_is_the_weighted_average_of_the_best() -> None:
    p = Power(np.zeros(2), PowerConfig(sigma=1.0, n_best=2, adapt=False))
    for theta, ret in (([1.0, 0.0], 1.0), ([0.0, 1.0], 3.0), ([5.0, 5.0], -4.0)):
        p.tell(np.array(theta), ret)
    u = return_weights(np.array([1.0, 3.0]), "exp", 3.0)
    np.testing.assert_allclose(p.mean, (u[0] * np.array([1, 0]) + u[1] * np.array([0, 1]))
                               / u.sum())


def test_searches_follow_the_seam() -> None:
    for method in ("power", "cem"):
        s = make_search(method, np.zeros(3))
        assert isinstance(s, PolicySearch) and isinstance(s.search, (Power, CEM))
    with pytest.raises(SoaprlError):
        make_search("cma", np.zeros(3))
    with pytest.raises(SoaprlError):
        make_search("power", np.zeros(3), {"bogus": 1})


class _Flat:
    """A search that never improves (for the restart rule)."""

    def __init__(self) -> None:
        self.mean = np.zeros(1)

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        return self.mean

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False) -> None:
        pass

    def state(self) -> dict:
        return {}


def test_restarts_only_when_stalled_and_failing() -> None:
    s = Restarting(_Flat, RestartConfig(patience=10, tol=0.1))
    for i in range(25):
        s.tell(np.zeros(1), 1.0 if i == 0 else 0.0, terminated=True)
    assert s.restarts >= 1
    capped = Restarting(_Flat, RestartConfig(patience=10, tol=0.1))
    for _ in range(50):
        capped.tell(np.zeros(1), 5000.0, terminated=False)
    assert capped.restarts == 0


def test_power_learns_to_balance_on_a_small_budget() -> None:
    cfg = TrainConfig(episodes=300, seed=1)
    runs = [run_training(cfg, i) for i in range(6)]
    first = np.mean([r.steps[:50].mean() for r in runs])
    last = np.mean([r.steps[-50:].mean() for r in runs])
    solved = sum(int(r.eval_steps[-1]) == 5000 for r in runs)
    assert last > 10 * first
    assert solved >= 3


def _reward_body(w: np.ndarray) -> dict:
    from soaprl.objectives.reward import LinearReward

    return LinearReward(cartpole_reward_features(), w, "cartpole", method="test").to_dict()


def _theta_centers() -> np.ndarray:
    spec = cartpole_reward_features()
    grid = np.stack(np.meshgrid(*[np.asarray(c) for c in spec.centers], indexing="ij"), -1)
    return grid.reshape(-1, 4)[:, 2]


def test_power_learns_under_a_shaped_learned_reward() -> None:
    # r(s) = w . phi(s), largest upright: not the step count, but balancing pays.
    w = 0.9 - np.abs(_theta_centers()) / 0.2
    cfg = TrainConfig(episodes=300, seed=1, reward=_reward_body(w), reward_name="test")
    runs = [run_training(cfg, i) for i in range(4)]
    first = np.mean([r.steps[:50].mean() for r in runs])
    last = np.mean([r.steps[-50:].mean() for r in runs])
    assert last > 5 * first
    assert not np.array_equal(runs[0].returns, runs[0].steps)


def test_return_transform_makes_curves_scale_invariant_and_takes_negatives() -> None:
    # Normalized features sum to 1, so w = c * ones gives r = c per step.
    ones = np.ones(256)
    a = run_training(TrainConfig(episodes=120, seed=2, reward=_reward_body(ones)), 0)
    b = run_training(TrainConfig(episodes=120, seed=2, reward=_reward_body(4.0 * ones)), 0)
    np.testing.assert_array_equal(a.steps, b.steps)
    np.testing.assert_allclose(b.returns, 4.0 * a.returns)
    # A reward that is negative everywhere: returns < 0, and the search learns to end early.
    neg = run_training(TrainConfig(episodes=200, seed=2, reward=_reward_body(-ones)), 0)
    assert neg.returns.max() < 0
    assert neg.steps[-50:].mean() < neg.steps[:50].mean()


def test_cem_improves_on_a_small_budget() -> None:
    cfg = TrainConfig(episodes=400, seed=1, method="cem")
    runs = [run_training(cfg, i) for i in range(4)]
    first = np.mean([r.steps[:40].mean() for r in runs])
    last = np.mean([r.steps[-40:].mean() for r in runs])
    assert last > 2 * first
