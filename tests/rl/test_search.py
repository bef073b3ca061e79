"""Policy search: return transform, PoWER/CEM learning on small budgets, restarts."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.rl.loop import run_policy_search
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
from soaprl.rl.training import TrainConfig, make_rollout, run_training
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


class _ReferencePowerMemory:
    """The PoWER memory rule written out plainly (a list, no heap), for comparison."""

    def __init__(self, n_best: int) -> None:
        self.n_best = n_best
        self.kept: list[tuple[float, int, np.ndarray]] = []
        self.count = 0

    def tell(self, theta: np.ndarray, ret: float) -> None:
        entry = (float(ret), self.count, np.array(theta, dtype=np.float64))
        self.count += 1
        if len(self.kept) < self.n_best:
            self.kept.append(entry)
            return
        worst = min(e[0] for e in self.kept)
        if ret < worst:
            return
        oldest_worst = min((e for e in self.kept if e[0] == worst), key=lambda e: e[1])
        self.kept[self.kept.index(oldest_worst)] = entry

    def mean(self, transform: str, beta: float) -> np.ndarray:
        returns = np.array([e[0] for e in self.kept])
        u = return_weights(returns, transform, beta)
        u = u / u.sum()
        return u @ np.stack([e[2] for e in self.kept])


def test_power_memory_matches_the_plain_reference_with_many_ties() -> None:
    # Returns from a small set of integers, so ties with the worst kept are frequent.
    rng = np.random.default_rng(11)
    cfg = PowerConfig(sigma=1.0, n_best=5, adapt=False)
    p, ref = Power(np.zeros(3), cfg), _ReferencePowerMemory(cfg.n_best)
    for _ in range(400):
        theta = rng.standard_normal(3)
        ret = float(rng.integers(0, 4))
        p.tell(theta, ret)
        ref.tell(theta, ret)
        np.testing.assert_allclose(p.mean, ref.mean(cfg.transform, cfg.beta), rtol=0, atol=1e-12)
    assert sorted(m[1] for m in p._memory) == sorted(e[1] for e in ref.kept)


def test_a_tie_with_the_worst_replaces_the_oldest_tied_one() -> None:
    p = Power(np.zeros(1), PowerConfig(sigma=1.0, n_best=3, adapt=False))
    for value, ret in ((1.0, 5.0), (2.0, 5.0), (3.0, 9.0)):
        p.tell(np.array([value]), ret)
    p.tell(np.array([4.0]), 5.0)  # tied with the worst (5): the oldest 5 (value 1) leaves
    assert sorted(float(m[2][0]) for m in p._memory) == [2.0, 3.0, 4.0]
    p.tell(np.array([5.0]), 4.0)  # worse than the worst: discarded
    assert sorted(float(m[2][0]) for m in p._memory) == [2.0, 3.0, 4.0]
    p.tell(np.array([6.0]), 7.0)  # strictly better: replaces the worst (value 2, return 5)
    assert sorted(float(m[2][0]) for m in p._memory) == [3.0, 4.0, 6.0]


def test_power_mean_keeps_moving_after_a_capped_return_is_reached() -> None:
    # +1 per "step" capped at 100: every theta within 5 of the optimum reaches the cap, and
    # sigma 1 around the start keeps almost every rollout there. The strictly-better rule
    # froze the mean once n_best rollouts had hit the cap.
    rng = np.random.default_rng(3)
    p = Power(np.zeros(2), PowerConfig(sigma=1.0, sigma_min=1.0, n_best=10, adapt=False))
    capped = 0
    means = []
    for _ in range(300):
        theta = p.ask(rng)
        ret = float(min(100, int(120 - 4 * np.linalg.norm(theta))))
        capped += ret == 100
        p.tell(theta, ret)
        means.append(p.mean.copy())
    assert capped > 250
    late = np.array(means[-100:])
    moves = np.count_nonzero(np.any(np.diff(late, axis=0) != 0, axis=1))
    assert moves > 80


class _RecordingSearch:
    """Wraps a search and records its mean after every tell."""

    def __init__(self, search: Restarting) -> None:
        self.search = search
        self.means: list[np.ndarray] = []

    @property
    def mean(self) -> np.ndarray:
        return self.search.mean

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        return self.search.ask(rng)

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False) -> None:
        self.search.tell(theta, ret, terminated)
        self.means.append(self.search.mean.copy())


def test_power_baseline_mean_keeps_moving_once_capped_on_the_cartpole() -> None:
    # The real task: baseline reward (+1 per step) with a 300-step cap, which PoWER reaches
    # well within the budget; after ten capped rollouts the old rule froze the mean for good.
    cfg = TrainConfig(episodes=400, seed=1, max_steps=300)
    rollout = make_rollout(cfg)
    search = _RecordingSearch(make_search("power", np.zeros(rollout.n_params)))
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(0,)))
    curves = run_policy_search(rollout, search, cfg.episodes, rng)
    capped = np.flatnonzero(curves.steps == 300)
    assert len(capped) >= 50
    tenth = int(capped[9])  # from here on the memory holds ten capped rollouts
    after = np.array(search.means[tenth:])
    moves = np.count_nonzero(np.any(np.diff(after, axis=0) != 0, axis=1))
    assert moves >= len(capped) - 10 - 5  # nearly every later capped rollout moved it


def test_cem_with_every_return_tied_refits_to_the_first_samples() -> None:
    # A capped return that every rollout reaches: the stable sort keeps sampling order, so the
    # elite are the first n_elite fresh samples and the mean moves every generation.
    from soaprl.rl.search import CEMConfig

    cfg = CEMConfig(sigma=1.0, sigma_min=0.5, population=10, elite_frac=0.3)
    cem = CEM(np.zeros(3), cfg)
    rng = np.random.default_rng(4)
    for _ in range(3):
        before = cem.mean.copy()
        batch = [cem.ask(rng) for _ in range(cfg.population)]
        for theta in batch:
            cem.tell(theta, 100.0)
        np.testing.assert_allclose(cem.mean, np.mean(batch[:3], axis=0))
        assert not np.allclose(cem.mean, before)


def test_cap_ties_treat_every_capped_rollout_alike() -> None:
    from soaprl.rl.search import Power, PowerConfig

    cfg = PowerConfig(n_best=3)  # cap_ties is the default (engine 3)
    plain = PowerConfig(n_best=3, cap_ties=False)
    searches = {"cap": Power(np.zeros(2), cfg), "plain": Power(np.zeros(2), plain)}
    # One failure, then three capped rollouts with high learned returns fill the memory.
    for s in searches.values():
        s.tell(np.array([9.0, 9.0]), -5.0, terminated=True)
        for k, ret in enumerate((10.0, 11.0, 12.0)):
            s.tell(np.array([float(k), 0.0]), ret, terminated=False)
        # A capped rollout with a lower learned return: the plain rule drops it, cap_ties
        # replaces the oldest kept rollout (the one with return 10) with it.
        s.tell(np.array([0.0, 7.0]), 3.0, terminated=False)
    kept = {name: sorted(m[0] for m in s._memory) for name, s in searches.items()}
    assert kept["plain"] == [10.0, 11.0, 12.0]
    assert kept["cap"] == [3.0, 11.0, 12.0]
    # A failed rollout is judged on its return as before.
    searches["cap"].tell(np.array([0.0, 0.0]), 1.0, terminated=True)
    assert sorted(m[0] for m in searches["cap"]._memory) == [3.0, 11.0, 12.0]


def test_cap_ties_change_nothing_without_a_failure_or_for_equal_capped_returns() -> None:
    from soaprl.rl.search import Power, PowerConfig

    rng = np.random.default_rng(0)
    # Fixed-duration episodes (never terminated, returns all different), and a baseline's
    # runs (failures below the cap, every rollout at the cap returning exactly 5000).
    fixed = [(float(rng.normal()), False) for _ in range(40)]
    capped = [(float(n), True) for n in rng.integers(10, 4000, 8)]
    capped += [(5000.0, False) if rng.random() < 0.7 else (float(rng.integers(10, 4000)), True)
               for _ in range(60)]
    for tells in (fixed, capped):
        a = Power(np.zeros(3), PowerConfig(n_best=4, cap_ties=False))
        b = Power(np.zeros(3), PowerConfig(n_best=4, cap_ties=True))
        for ret, term in tells:
            theta = rng.normal(size=3)
            a.tell(theta, ret, term)
            b.tell(theta, ret, term)
            np.testing.assert_array_equal(a.mean, b.mean)
