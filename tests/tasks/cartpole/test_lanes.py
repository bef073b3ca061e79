"""Lane-batched episodes equal the single-episode kernel on every lane; the lane math equals libm to 1 ulp."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from soaprl.rl.lane_math import vexp, vexp_reference, vsincos, vsincos_reference
from soaprl.rl.rollout import kernel_grid
from soaprl.rl.simd import WIDTH, load, smoke_test, store
from soaprl.tasks.cartpole.features import cartpole_policy_features
from soaprl.tasks.cartpole.kernels import cartpole_episode
from soaprl.tasks.cartpole.lanes import LANES, lanes_support
from soaprl.tasks.cartpole.rollout import make_cartpole_rollout
from soaprl.tasks.cartpole.scenarios import SCENARIOS
from soaprl.tasks.cartpole.selftest import agree, run_lanes, run_single, workload
from tests.rl.helpers import lqr_theta


@njit(cache=True)
def _exp_all(x, out):  # noqa: ANN001
    for i in range(0, x.shape[0], WIDTH):
        store(out, i, vexp(load(x, i)))


@njit(cache=True)
def _sincos_all(x, s, c):  # noqa: ANN001
    for i in range(0, x.shape[0], WIDTH):
        a, b = vsincos(load(x, i))
        store(s, i, a)
        store(c, i, b)


def _ulps(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    return np.abs(got - want) / np.spacing(np.abs(want))


def test_vector_type_compiles_and_computes() -> None:
    assert smoke_test()


@pytest.mark.parametrize("lo, hi", [(-700.0, 700.0), (-25.0, 25.0), (-1e-3, 1e-3)])
def test_vexp_within_one_ulp_of_libm_and_equal_to_its_numpy_twin(lo: float, hi: float) -> None:
    x = np.random.default_rng(0).uniform(lo, hi, 64 * WIDTH * 100)
    out = np.empty_like(x)
    _exp_all(x, out)
    assert _ulps(out, np.exp(x)).max() <= 1.0
    np.testing.assert_array_equal(out, vexp_reference(x))


@pytest.mark.parametrize("r", [0.78, 0.21, 1e-3])
def test_vsincos_within_one_ulp_of_libm(r: float) -> None:
    x = np.random.default_rng(1).uniform(-r, r, 64 * WIDTH * 100)
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_all(x, s, c)
    assert _ulps(s, np.sin(x)).max() <= 1.0
    assert _ulps(c, np.cos(x)).max() <= 1.0
    rs, rc = vsincos_reference(x)
    np.testing.assert_array_equal(s, rs)
    np.testing.assert_array_equal(c, rc)


def _wide_workload(n: int) -> dict[str, np.ndarray]:
    # Start states far off: beyond the sin/cos range, far outside the grid (the exact path),
    # a NaN-free but huge velocity, and states that fail on the first step.
    wl = workload(n, seed=5, max_steps=400)
    rng = np.random.default_rng(6)
    wl["starts"] = np.column_stack([rng.uniform(-2.3, 2.3, n), rng.uniform(-40.0, 40.0, n),
                                    rng.uniform(-1.2, 1.2, n), rng.uniform(-40.0, 40.0, n)])
    wl["starts"][0] = (0.0, 1e6, 0.0, 0.0)
    wl["starts"][1] = (0.0, 0.0, 3.0, 0.0)
    return wl


@pytest.mark.parametrize("kind", ["mixed", "balancing", "wide"])
def test_every_lane_equals_the_single_episode_kernel(kind: str) -> None:
    if kind == "mixed":
        wl = workload(3 * LANES + 5, seed=2)  # random, perturbed LQR, near-LQR; both rewards
    elif kind == "balancing":
        wl = workload(LANES + 3, seed=3, max_steps=5000)
        wl["thetas"][:] = lqr_theta()  # balance to the cap: lanes and refill over long episodes
        wl["thetas"][::2] += 0.01 * np.random.default_rng(4).normal(size=(len(wl["thetas"][::2]), 256))
    else:
        wl = _wide_workload(2 * LANES + 3)
    got = run_lanes(wl)
    want = run_single(wl)
    assert agree(got[:3], want), (got[0], want[0])
    assert want[0].sum() <= got[3]  # lane-steps spent cover the steps done
    if kind == "balancing":
        assert (want[0] == 5000).any()
    # The general kernel too (the lanes follow its summation order).
    dims, centers, counts, iw, steps = kernel_grid(cartpole_policy_features())
    for e in range(wl["starts"].shape[0]):
        n, ret, failed = cartpole_episode(
            wl["starts"][e], wl["params"][e], wl["thetas"][e], dims, centers, counts, iw, steps, True,
            int(wl["linear"][e]), wl["ws"][e], dims, centers, counts, iw, steps, True, True,
            int(wl["max_steps"][e]), np.empty((0, 4)))
        assert (n, failed) == (got[0][e], got[2][e])
        assert got[1][e] == pytest.approx(ret, rel=1e-9, abs=1e-9)


def test_lanes_support_only_the_cartpole_grid_with_a_shared_reward() -> None:
    from soaprl.features import RBFSpec
    from soaprl.objectives.reward import LinearReward

    opts = SCENARIOS["nominal"].env_options
    spec = cartpole_policy_features()
    assert lanes_support(make_cartpole_rollout(opts))
    assert lanes_support(make_cartpole_rollout(opts, reward=LinearReward(spec, np.ones(256), "cartpole")))
    other = RBFSpec.grid((0, 2), (-2.0, -0.2), (2.0, 0.2), (5, 3), 4)
    assert not lanes_support(make_cartpole_rollout(opts, reward=LinearReward(other, np.ones(15), "cartpole")))
    assert not lanes_support(make_cartpole_rollout(opts, generic=True))
