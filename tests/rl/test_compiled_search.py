"""The compiled PoWER/CEM/restarts (rl/compiled_search) follow the Python searches rule for rule."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.rl import compiled_search as cs
from soaprl.rl.search import CEMConfig, PowerConfig, RestartConfig, make_search
from soaprl.rl.simd import Choice, choose


def _drive(method: str, options: dict, returns, failed, restart: RestartConfig, n: int = 6):  # noqa: ANN001, ANN202
    """Tell both implementations the same rollouts (same noise); their means after each tell."""
    rng = np.random.default_rng(0)
    theta0 = rng.normal(size=n)
    py = make_search(method, theta0, options, restart)
    full = {**(PowerConfig() if method == "power" else CEMConfig()).__dict__, **options}
    st = cs.SearchState(cs.config_row(method, full, restart.patience, restart.tol), theta0)
    noise_rng = np.random.default_rng(1)
    means = []
    for ret, fail in zip(returns, failed, strict=True):
        noise = noise_rng.standard_normal(n)
        a = py.search.mean + py.search.sigma * noise  # what ask() draws, with this noise
        b = st.ask(0, noise)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
        py.tell(a, ret, fail)
        st.tell(0, b, ret, fail)
        means.append((py.mean.copy(), st.mean[0].copy(), py.search.sigma.copy(), st.sigma[0].copy()))
        assert py.restarts == int(st.st[0, cs.RESTARTS])
    return means


@pytest.mark.parametrize("transform", ["exp", "shift"])
def test_power_with_ties_capped_returns_and_restarts(transform: str) -> None:
    rng = np.random.default_rng(2)
    # Many exact ties (a capped return), negatives, and a stall that restarts.
    returns = np.concatenate([rng.integers(0, 5, 60).astype(float), np.full(40, 5000.0),
                              -rng.random(30), np.full(150, -1.0)])
    failed = returns < 5000.0
    means = _drive("power", {"transform": transform, "n_best": 5, "adapt": transform == "shift"},
                   returns, failed, RestartConfig(patience=20, tol=0.1))
    for a, b, sa, sb in means:
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("cap_ties", [False, True])
def test_power_ties_on_the_cap_for_a_learned_reward(cap_ties: bool) -> None:
    rng = np.random.default_rng(3)
    # A learned reward: failures with low returns, then capped rollouts whose returns all
    # differ (no exact tie), a restart in the middle, then capped and failed mixed.
    returns = np.concatenate([rng.random(20), 10.0 + rng.random(60), rng.random(10), 10.0 + rng.random(60)])
    failed = np.concatenate([np.ones(20, bool), np.zeros(60, bool), np.ones(10, bool), rng.random(60) < 0.3])
    means = _drive("power", {"n_best": 4, "cap_ties": cap_ties}, returns, failed,
                   RestartConfig(patience=15, tol=0.5))
    for a, b, sa, sb in means:
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-12)
    if cap_ties:
        plain = _drive("power", {"n_best": 4, "cap_ties": False}, returns, failed,
                       RestartConfig(patience=15, tol=0.5))
        assert not np.allclose(means[-1][0], plain[-1][0])  # the rule does change a learned reward's run


def test_cem_is_bit_identical_including_ties_and_restarts() -> None:
    rng = np.random.default_rng(3)
    returns = np.concatenate([rng.integers(0, 3, 80).astype(float), np.full(200, 7.0)])
    means = _drive("cem", {"population": 7, "elite_frac": 0.5, "smoothing": 0.7}, returns,
                   np.ones(returns.size, dtype=bool), RestartConfig(patience=30, tol=0.2))
    for a, b, sa, sb in means:
        np.testing.assert_array_equal(b, a)
        np.testing.assert_array_equal(sb, sa)


def test_config_rows_match_python_rounding() -> None:
    row = cs.config_row("cem", {**CEMConfig().__dict__, "population": 10, "elite_frac": 0.25}, 5, 0.1)
    assert row[cs.N_ELITE] == round(2.5) == 2  # halves to even, as CEM.tell
    with pytest.raises(Exception):  # noqa: B017
        cs.config_row("cma", {}, 1, 0.1)


def test_choose_falls_back_with_one_warning(monkeypatch) -> None:  # noqa: ANN001
    from soaprl.rl import simd

    monkeypatch.setattr(simd, "_CHOICES", {})
    monkeypatch.delenv("SOAPRL_SIMD", raising=False)
    with pytest.warns(RuntimeWarning, match="scalar kernel used: vectorized and scalar kernels disagree"):
        got = choose("t1", lambda: (False, 1.0, 2.0))
    assert got == Choice(False, "vectorized and scalar kernels disagree")
    with pytest.warns(RuntimeWarning, match="not faster"):
        assert not choose("t2", lambda: (True, 2.0, 1.0)).vectorized
    with pytest.warns(RuntimeWarning, match="self-test failed: RuntimeError"):
        assert not choose("t3", lambda: (_ for _ in ()).throw(RuntimeError("no vectors"))).vectorized
    assert choose("t4", lambda: (True, 1.0, 3.0)).vectorized
    assert choose("t1", lambda: (True, 1.0, 3.0)).vectorized is False  # decided once per process
    monkeypatch.setenv("SOAPRL_SIMD", "0")
    assert not choose("t5", lambda: (True, 1.0, 3.0)).vectorized
