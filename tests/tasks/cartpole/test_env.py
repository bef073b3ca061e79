"""The continuous cart-pole: gymnasium compliance, equivalence with CartPole-v1, parameters."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import soaprl  # noqa: F401  (registers the envs)
from soaprl.errors import SoaprlError
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
from soaprl.tasks.cartpole.physics import CartPoleParams, cartpole_step


def test_passes_check_env():
    check_env(gym.make("soaprl/ContinuousCartPole-v0").unwrapped, skip_render_check=False)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bang_bang_matches_gymnasium_cartpole(seed):
    ref = gym.make("CartPole-v1").unwrapped
    ref.reset(seed=seed)
    env = ContinuousCartPoleEnv(init_state=np.array(ref.state, dtype=np.float64))
    env.reset()
    rng = np.random.default_rng(seed)
    for _ in range(200):
        a = int(rng.integers(2))
        _, _, ref_term, _, _ = ref.step(a)
        _, reward, term, _, _ = env.step([1.0 if a == 1 else -1.0])
        np.testing.assert_allclose(env.state, np.array(ref.state), rtol=0, atol=1e-12)
        assert term == ref_term and reward == 1.0
        if term:
            break
    assert term, "a random bang-bang policy should fail within 200 steps"


def test_compiled_step_equals_python_twin():
    params = CartPoleParams(masspole=0.3, half_length=0.7).as_array()
    rng = np.random.default_rng(0)
    for _ in range(100):
        s = rng.uniform(-1, 1, 4)
        a = rng.uniform(-1, 1)
        out_c, out_p = np.empty(4), np.empty(4)
        f_c = cartpole_step(s, a, params, out_c)
        f_p = cartpole_step.py_func(s, a, params, out_p)
        np.testing.assert_array_equal(out_c, out_p)
        assert f_c == f_p


def test_parameters_change_dynamics_and_step_cap():
    s0 = (0.0, 0.0, 0.05, 0.0)
    light = ContinuousCartPoleEnv(init_state=s0, max_steps=3)
    heavy = ContinuousCartPoleEnv(init_state=s0, masscart=2.0, max_steps=3)
    light.reset()
    heavy.reset()
    a, b = light.step([1.0])[0], heavy.step([1.0])[0]
    b = heavy.step([1.0])[0]
    a = light.step([1.0])[0]
    assert a[1] > b[1]  # the same force accelerates the heavier cart less
    *_, trunc = light.step([0.0])[:4]
    assert trunc and light.steps == 3


def test_initial_state_sampling_range():
    env = ContinuousCartPoleEnv(init_low=(-1, 0, 0, 0), init_high=(1, 0, 0, 0))
    xs = [env.reset(seed=i)[0][0] for i in range(20)]
    assert min(xs) < -0.3 and max(xs) > 0.3 and all(-1 <= x <= 1 for x in xs)
    fixed = ContinuousCartPoleEnv(init_state=(0.5, 0, 0, 0))
    assert fixed.reset(seed=3)[0][0] == 0.5


@pytest.mark.parametrize(
    "kwargs",
    [{"masspole": 0.0}, {"masscart": -1.0}, {"tau": float("nan")}, {"init_state": (0, 0, float("inf"), 0)},
     {"init_state": (0, 0)}],
)
def test_bad_parameters_are_refused(kwargs):
    with pytest.raises(SoaprlError):
        ContinuousCartPoleEnv(**kwargs)


def test_render_shows_the_pole():
    from soaprl.tasks.cartpole.render import POLE_COLOUR

    env = ContinuousCartPoleEnv(init_state=(0, 0, 0, 0), render_mode="rgb_array")
    env.reset()
    img = env.render()
    # Upright pole: its colour directly above the cart centre.
    col = img.shape[1] // 2
    assert tuple(img[150, col]) == POLE_COLOUR
    assert tuple(img[150, col + 100]) != POLE_COLOUR
