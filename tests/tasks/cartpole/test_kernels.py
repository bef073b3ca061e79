"""The compiled episode equals the plain-Python gymnasium loop; the factorized grid equals RBFs."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.features import RBFSpec, rbf_reference
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.grid_kernels import grid_value
from soaprl.rl.rollout import kernel_grid
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
from soaprl.tasks.cartpole.features import cartpole_policy_features
from soaprl.tasks.cartpole.reference import reference_episode
from soaprl.tasks.cartpole.rollout import CartPoleRollout, make_cartpole_rollout
from soaprl.tasks.cartpole.scenarios import SCENARIOS
from tests.rl.helpers import lqr_theta

SPEC = cartpole_policy_features()


def _rewards() -> list[LinearReward | None]:
    rng = np.random.default_rng(3)
    other = RBFSpec.grid((0, 2), (-2.0, -0.2), (2.0, 0.2), (5, 3), 4)
    irregular = RBFSpec((2, 3), ((-0.2, -0.05, 0.0, 0.2), (-1.0, 1.0)), (0.1, 0.8), 4)
    return [
        None,
        LinearReward(SPEC, rng.normal(size=256), "cartpole", scale=0.7),
        LinearReward(other, rng.normal(size=15), "cartpole"),
        LinearReward(irregular, rng.normal(size=8), "cartpole"),
    ]


@pytest.mark.parametrize("scenario", ["nominal", "heavy-pole", "cart-velocity"])
@pytest.mark.parametrize("reward_index", [0, 1, 2, 3])
def test_kernel_matches_gymnasium_reference(scenario: str, reward_index: int) -> None:
    reward = _rewards()[reward_index]
    sc = SCENARIOS[scenario]
    rng = np.random.default_rng(reward_index)
    for theta in (lqr_theta(), lqr_theta() + 0.3 * rng.normal(size=256), rng.normal(size=256)):
        env = ContinuousCartPoleEnv(**sc.env_options, max_steps=1500)
        want = reference_episode(env, LinearPolicy(SPEC, theta), reward)
        for generic in (False, True):  # the cart-pole grid's own kernel, and the general one
            fast = make_cartpole_rollout(sc.env_options, reward=reward, max_steps=1500,
                                   generic=generic)
            assert fast.specialized is not generic
            got = fast.run(theta, record=True)
            assert got.steps == want.steps
            assert got.terminated == want.terminated
            np.testing.assert_allclose(got.states, want.states, rtol=0, atol=1e-9)
            assert got.ret == pytest.approx(want.ret, rel=1e-9, abs=1e-9)
            if reward is None:
                assert got.ret == got.steps


def test_general_kernel_with_another_policy_grid() -> None:
    spec = RBFSpec.grid((0, 1, 2, 3), (-2, -2, -0.2, -2), (2, 2, 0.2, 2), (3, 3, 5, 3), 4)
    theta = np.random.default_rng(4).normal(size=spec.n_features)
    sc = SCENARIOS["nominal"]
    fast = make_cartpole_rollout(sc.env_options, policy_spec=spec, max_steps=500)
    assert not fast.specialized
    got = fast.run(theta, record=True)
    env = ContinuousCartPoleEnv(**sc.env_options, max_steps=500)
    want = reference_episode(env, LinearPolicy(spec, theta))
    assert got.steps == want.steps
    np.testing.assert_allclose(got.states, want.states, rtol=0, atol=1e-9)


def test_kernel_is_deterministic_and_baseline_return_is_steps() -> None:
    sc = SCENARIOS["nominal"]
    ro = make_cartpole_rollout(sc.env_options)
    a, b = ro.run(lqr_theta()), ro.run(lqr_theta())
    assert (a.steps, a.ret, a.terminated) == (b.steps, b.ret, b.terminated)
    assert a.steps == 5000 and not a.terminated


@pytest.mark.parametrize("normalized", [True, False])
def test_factorized_grid_value_equals_rbf_features(normalized: bool) -> None:
    rng = np.random.default_rng(1)
    specs = [
        RBFSpec.grid((0, 1, 2, 3), (-1.5, -2, -0.2, -2), (1.5, 2, 0.2, 2), (4, 4, 4, 4), 4,
                     normalized=normalized),
        RBFSpec.grid((0, 2, 3), (-1, -0.2, -1), (1, 0.2, 1), (3, 5, 2), 4, normalized=normalized),
        RBFSpec((1, 2), ((-1.0, 0.5, 2.0), (-0.2, 0.0, 0.05, 0.2)), (0.7, 0.1), 4,
                normalized=normalized),
        RBFSpec.grid((2,), (-0.2,), (0.2,), (6,), 4, normalized=normalized),
    ]
    for spec in specs:
        arrays = kernel_grid(spec)
        w = rng.normal(size=spec.n_features)
        for _ in range(50):
            s = rng.normal(size=4) * [2.0, 3.0, 0.3, 3.0]
            want = float(w @ rbf_reference(spec, s))
            got = grid_value(w, s, *arrays, spec.normalized)
            assert got == pytest.approx(want, rel=1e-10, abs=1e-12)


@pytest.mark.parametrize("far", [30.0, 52.0, 80.0, -500.0, 1e6])
def test_far_outside_the_grid_is_finite_and_matches_rbf_into(far: float) -> None:
    arrays = kernel_grid(SPEC)
    w = np.arange(256, dtype=float)
    for s in (np.array([0.0, far, 0.0, 0.0]), np.array([0.0, far, 0.1, -far])):
        got = grid_value(w, s, *arrays, True)
        want = float(w @ SPEC(s))  # rbf_into: per-row normalization, nearest-center fallback
        assert np.isfinite(got) and got == pytest.approx(want, rel=1e-9)


def test_every_scenario_builds_a_rollout() -> None:
    for name in SCENARIOS:
        sc = SCENARIOS[name]
        out = make_cartpole_rollout(sc.env_options, max_steps=50).run(np.zeros(256))
        assert 1 <= out.steps <= 50


@pytest.mark.parametrize("xdot", [30.0, 52.0, -80.0])
def test_both_kernels_handle_states_far_outside_the_grid(xdot: float) -> None:
    from soaprl.tasks.cartpole.physics import CartPoleParams

    reward = _rewards()[1]
    theta = np.random.default_rng(8).normal(size=256)
    env = ContinuousCartPoleEnv(**SCENARIOS["nominal"].env_options, max_steps=50)
    want = reference_episode(env, LinearPolicy(SPEC, theta), reward,
                             init_state=np.array([0.0, xdot, 0.0, 40.0]))
    for generic in (False, True):
        ro = CartPoleRollout(CartPoleParams(), (0.0, xdot, 0.0, 40.0), reward=reward,
                             max_steps=50, generic=generic)
        got = ro.run(theta, record=True)
        assert got.steps == want.steps
        np.testing.assert_allclose(got.states, want.states, rtol=0, atol=1e-9)
        assert got.ret == pytest.approx(want.ret, rel=1e-9)
