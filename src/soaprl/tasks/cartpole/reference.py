"""The plain-Python twin of the compiled episode: a gymnasium loop with numpy features.

This is the loop people write around gymnasium (``env.step`` plus ``spec(state)`` and a dot
product every step). Tests compare `soaprl.rl.rollout.CartPoleRollout` against it, and
the throughput benchmark times both.
"""

from __future__ import annotations

import numpy as np

from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.rollout import EpisodeOutcome
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv


def reference_episode(
    env: ContinuousCartPoleEnv,
    policy: LinearPolicy,
    reward: LinearReward | None = None,
    *,
    init_state: np.ndarray | None = None,
) -> EpisodeOutcome:
    """One episode of ``policy`` in ``env``: (steps balanced, return, visited states).

    The return sums ``reward(s_t)`` over the states actions were taken in (+1 per step for
    the baseline), the same convention as the compiled kernel.
    """
    options = None if init_state is None else {"state": init_state}
    obs, _ = env.reset(options=options)
    states = []
    ret = 0.0
    steps = 0
    while True:
        states.append(obs)
        features = policy.spec(obs)
        action = policy.act_features(features)
        ret += 1.0 if reward is None else float(reward.effective_w @ reward.spec(obs))
        obs, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            break
    if reward is not None and reward.absorbing:
        # The absorbing state's steps up to the env's cap, paid directly (no shift: the reference).
        ret += reward.scale * reward.w_abs * (env.max_steps - steps)
    return EpisodeOutcome(steps, ret, bool(terminated), states=np.array(states))
