"""LearnedReward wrapper: the per-step convention, and stable-baselines3 PPO trains on it."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
from soaprl.tasks.cartpole.features import cartpole_reward_features
from soaprl.wrappers import LearnedReward


def _upright_reward() -> LinearReward:
    spec = cartpole_reward_features()
    grid = np.stack(np.meshgrid(*[np.asarray(c) for c in spec.centers], indexing="ij"), -1)
    grid = grid.reshape(-1, 4)
    return LinearReward(spec, 1.0 - np.abs(grid[:, 2]) / 0.2 - 0.1 * np.abs(grid[:, 0]),
                        "cartpole", method="test")


def test_episode_of_wrapper_rewards_equals_the_reward_return() -> None:
    reward = _upright_reward()
    env = LearnedReward(ContinuousCartPoleEnv(max_steps=300), reward)
    obs, _ = env.reset(seed=1)
    states, total, rng = [obs], 0.0, np.random.default_rng(0)
    while True:
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, size=1))
        total += r
        assert info["baseline_reward"] == 1.0 and info["learned_reward"] == r
        if term or trunc:
            break
        states.append(obs)
    assert total == pytest.approx(reward.episode_return(np.array(states)), rel=1e-12)


def test_wrapper_checks_the_state_size_and_reset() -> None:
    small = LinearReward(RBFSpec.grid((0,), (-1.0,), (1.0,), (3,), 1), np.ones(3), "cartpole")
    with pytest.raises(SoaprlError):
        LearnedReward(ContinuousCartPoleEnv(), small)
    with pytest.raises(SoaprlError):
        LearnedReward(ContinuousCartPoleEnv(), _upright_reward()).step(np.zeros(1))


def _mean_length(policy, n: int = 5) -> float:  # noqa: ANN001
    env = ContinuousCartPoleEnv(max_steps=500)
    lengths = []
    for i in range(n):
        obs, _ = env.reset(seed=100 + i)
        steps, done = 0, False
        while not done:
            obs, _, term, trunc, _ = env.step(policy(obs))
            done, steps = term or trunc, steps + 1
        lengths.append(steps)
    return float(np.mean(lengths))


def test_stable_baselines3_ppo_learns_on_the_learned_reward() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    env = LearnedReward(ContinuousCartPoleEnv(max_steps=500), _upright_reward())
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=64, n_epochs=5,
                    learning_rate=1e-3, seed=0, device="cpu", verbose=0)
    model.learn(4096)
    before = _mean_length(lambda obs: np.zeros(1))
    after = _mean_length(lambda obs: model.predict(obs, deterministic=True)[0])
    assert after > 2 * before


@pytest.mark.filterwarnings("ignore:.*different from the unwrapped version")
def test_wrapped_env_passes_the_gymnasium_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    check_env(LearnedReward(ContinuousCartPoleEnv(max_steps=200), _upright_reward()),
              skip_render_check=True)
