"""Train stable-baselines3 PPO on the cart-pole under a learned (SOAP) reward.

    python examples/sb3_learned_reward.py [REWARD.json] [--steps N]

Without a reward file, a simulated `noisy` teacher teaches the cart-pole first (the paper's
two chained runs, about two seconds) and its SOAP reward is used. The agent only ever sees the
learned reward; the steps it balances are measured with the engineered task measure.
Needs the `sb3` extra (pip install -e ".[sb3]").
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from soaprl.objectives.reward import LinearReward
from soaprl.tasks.cartpole.env import PAPER_INIT_STATES, ContinuousCartPoleEnv
from soaprl.wrappers import LearnedReward


def taught_reward(workdir: Path) -> LinearReward:
    """SOAP reward of two chained teaching runs with the simulated noisy teacher."""
    from soaprl.teaching import TeachConfig, teach

    first = teach(TeachConfig(seed=0, env_options={"init_state": PAPER_INIT_STATES[0]}),
                  workdir / "run1.db")
    second = teach(TeachConfig(seed=0, env_options={"init_state": PAPER_INIT_STATES[1]}),
                   workdir / "run2.db", init_reward=first.reward)
    return second.reward


def steps_balanced(model, episodes: int = 5) -> float:  # noqa: ANN001
    """Mean episode length of the deterministic policy from random near-upright starts."""
    env = ContinuousCartPoleEnv(max_steps=1000)
    lengths = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        done, steps = False, 0
        while not done:
            obs, _, terminated, truncated, _ = env.step(model.predict(obs, deterministic=True)[0])
            done, steps = terminated or truncated, steps + 1
        lengths.append(steps)
    return float(np.mean(lengths))


def main() -> None:
    """Teach or load a reward, wrap the env, train PPO, report steps balanced."""
    from stable_baselines3 import PPO

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reward", nargs="?", type=Path, help="a reward file (JSON)")
    parser.add_argument("--steps", type=int, default=20_000, help="PPO environment steps")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        reward = (LinearReward.load(args.reward, task="cartpole") if args.reward
                  else taught_reward(Path(tmp)))
    env = LearnedReward(ContinuousCartPoleEnv(max_steps=1000), reward)
    model = PPO("MlpPolicy", env, n_steps=1024, batch_size=64, learning_rate=1e-3, seed=0,
                device="cpu", verbose=0)
    print(f"before training: {steps_balanced(model):.0f} steps balanced")
    model.learn(args.steps)
    print(f"after {args.steps} PPO steps on the {reward.method} reward: "
          f"{steps_balanced(model):.0f} steps balanced (cap 1000)")


if __name__ == "__main__":
    main()
