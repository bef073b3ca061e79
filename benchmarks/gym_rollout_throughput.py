"""Generic gymnasium rollout against bare ``env.step``, side by side, on Pendulum-v1.

Bare: ``gymnasium.make("Pendulum-v1")`` stepped with uniformly random actions drawn up front
(so the loop times ``env.step`` alone), reset when an episode ends. Rollout:
:class:`soaprl.rl.gym_rollout.GymRollout` running a random linear policy under a learned
(random) reward on the same env: per step, the env's step plus soaprl's part (policy and
reward RBF features, action scaling, reward, state record). Two rollouts are timed:

- ``examples/pendulum/pendulum.toml``: 16 x 9 policy and 8 x 5 reward grids over
  (theta, thetadot), theta from the observation by the task file's Python state function;
- the same env with the observation as the state (a 3 x 3 x 7 grid over cos, sin, thetadot),
  which leaves only the compiled kernel.

Measurements alternate (bare, rollout, bare, ...) for ``--repeats`` rounds and the best of
each is kept, so load from other processes hits both alike. The goal is ratio >= 0.5:
soaprl's part of a step costs at most as much as the env's own step.

    python benchmarks/gym_rollout_throughput.py [--steps 20000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from soaprl.gym_task import gym_task  # noqa: E402
from soaprl.objectives.reward import LinearReward  # noqa: E402
from soaprl.rl.gym_rollout import GymRollout  # noqa: E402
from soaprl.task import get_task  # noqa: E402

TASK_FILE = Path(__file__).resolve().parents[1] / "examples" / "pendulum" / "pendulum.toml"


def bare_steps_per_second(steps: int, seed: int = 0) -> float:
    """env.step with pre-drawn random actions, resetting at episode ends."""
    env = gym.make("Pendulum-v1")
    actions = np.random.default_rng(seed).uniform(-2.0, 2.0, size=(steps, 1)).astype(np.float32)
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset(seed=seed)
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def rollout_steps_per_second(rollout: GymRollout, steps: int, seed: int = 0) -> float:
    """Whole episodes of a random policy (its weights drawn up front) until ``steps`` steps."""
    rng = np.random.default_rng(seed)
    thetas = rng.normal(0.0, 1.0, size=(steps // rollout.max_steps + 1, rollout.n_params))
    done = 0
    t0 = time.perf_counter()
    for theta in thetas:
        done += rollout.run(theta).steps
        if done >= steps:
            break
    return done / (time.perf_counter() - t0)


def observation_task():  # noqa: ANN201
    """Pendulum-v1 with the observation as the state (no Python state function)."""
    return gym_task(
        "pendulum-obs", "Pendulum-v1",
        controller=lambda s: np.array([-2.0 * s[2]]),
        policy_features={"dims": [0, 1, 2], "lows": [-1, -1, -8], "highs": [1, 1, 8],
                         "counts": [3, 3, 7]},
        success_return=-200.0,
    )


def with_reward(task) -> GymRollout:  # noqa: ANN001
    """A rollout of ``task`` under a random learned reward over its reward features."""
    spec = task.reward_features()
    w = np.random.default_rng(1).normal(size=spec.n_features)
    reward = LinearReward(spec, w, task.name, task_hash=task.source_hash)
    return GymRollout(task, reward=reward)


def main() -> None:
    """Measure side by side and print the ratios."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rollouts = {"task file (state function)": with_reward(get_task(TASK_FILE)),
                "observation as state": with_reward(observation_task())}
    for r in rollouts.values():  # compile and warm up
        rollout_steps_per_second(r, 2 * r.max_steps)
    bare_steps_per_second(1000)
    best = {"bare": 0.0, **{k: 0.0 for k in rollouts}}
    for _ in range(args.repeats):
        best["bare"] = max(best["bare"], bare_steps_per_second(args.steps))
        for name, r in rollouts.items():
            best[name] = max(best[name], rollout_steps_per_second(r, args.steps))
    bare = best["bare"]
    print(f"bare env.step (random actions):      {bare:9.0f} steps/s  ({1e6 / bare:5.1f} us/step)")
    for name in rollouts:
        sps = best[name]
        extra = 1e6 / sps - 1e6 / bare
        print(f"GymRollout, {name:26s} {sps:9.0f} steps/s  ({1e6 / sps:5.1f} us/step, soaprl's "
              f"part {extra:4.1f} us)  ratio {sps / bare:.2f}")


if __name__ == "__main__":
    main()
