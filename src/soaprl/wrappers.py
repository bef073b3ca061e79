"""`LearnedReward`: a gymnasium wrapper that replaces an env's reward with a learned one.

Any RL library that speaks gymnasium (stable-baselines3, CleanRL scripts, ...) can then train
on a reward learned by SOAP, REIRL or REIRLp. The reward of step t is r(s_t) = w . phi(s_t) on
the state the action was taken in, the convention of the compiled rollouts and of SOAP's
Phi(zeta) = sum_t phi(s_t), so an episode's summed wrapper rewards equal
``reward.episode_return(states)``. The env's own reward is kept in ``info["baseline_reward"]``.
A reward with an absorbing end pays (w - w_abs) . phi(s_t) per step, the absorbing state 0:
the sum then differs from ``episode_return`` by the constant H w_abs, which no RL update sees.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward


def check_reward_env(env: Any, reward: Any, what: str, env_type: type, task_of: Any = None) -> None:
    """Refuse, in one line, what is not an env of ``env_type`` and a
    [`LinearReward`][soaprl.objectives.reward.LinearReward] of the env's task (a soaprl env knows its task:
    ``soaprl_task``)."""
    if not isinstance(env, env_type):
        raise SoaprlError(f"{what}: expected a {env_type.__name__}, got {type(env).__name__}")
    if not isinstance(reward, LinearReward):
        raise SoaprlError(f"{what}: expected a LinearReward (soaprl.LinearReward.load(path)), got "
                          f"{type(reward).__name__}")
    task = task_of(env) if task_of is not None else _wrapper_attr(env, "soaprl_task")
    if isinstance(task, str) and reward.task and task != reward.task:
        raise SoaprlError(f"{what}: the reward is for task {reward.task!r}, the env is task {task!r}'s")
    if task is None:  # a plain gymnasium env: compare its id with the reward's task file's env
        made, wanted = _env_id(env), reward_env_id(reward)
        if made and wanted and made != wanted:
            raise SoaprlError(f"{what}: the reward is for task {reward.task!r} over env {wanted}, the "
                              f"env is {made}")


def _env_id(env: Any) -> str | None:
    for holder in (env, getattr(env, "unwrapped", None)):
        spec_id = getattr(getattr(holder, "spec", None), "id", None)
        if isinstance(spec_id, str):
            return spec_id
    return None


def reward_env_id(reward: LinearReward) -> str | None:
    """The gymnasium id of the env a reward's task file teaches on, read from the file's TOML
    (no code of it runs), or None: a built-in task, a factory, a file no longer there."""
    from soaprl.limits import load_toml

    teach = reward.config.get("teach") if isinstance(reward.config, dict) else None
    source = teach.get("task") if isinstance(teach, dict) else None
    if not isinstance(source, str) or not source.endswith(".toml"):
        return None
    try:
        from pathlib import Path

        env = load_toml(Path(source).read_text(encoding="utf-8")).get("env")
    except (OSError, ValueError, SoaprlError):
        return None
    return env if isinstance(env, str) and ":" not in env else None


def _wrapper_attr(env: Any, name: str) -> Any:
    try:  # through every wrapper (gymnasium no longer forwards plain attribute lookups)
        return env.get_wrapper_attr(name)
    except (AttributeError, Exception):
        return None


class LearnedReward(gym.Wrapper):
    """Reward r(s_t) = ``reward(state)`` for each step, the state before the action.

    The state is ``info[state_key]`` when the env reports it (soaprl envs report their exact
    float64 state there), else the observation.
    """

    def __init__(self, env: gym.Env, reward: LinearReward, *, state_key: str = "state") -> None:
        check_reward_env(env, reward, "LearnedReward", gym.Env)
        super().__init__(env)
        shape = getattr(env.observation_space, "shape", None)
        if shape is None or len(shape) != 1 or shape[0] != reward.spec.state_size:
            raise SoaprlError(
                f"the reward's features are over a {reward.spec.state_size}-entry state, the "
                f"env observes shape {shape}"
            )
        self.reward = reward
        self.state_key = state_key
        # An absorbing end: shifted per-step weights, the absorbing state pays 0 (LinearReward.step_weights).
        self._w = reward.step_weights()[0]
        self._state: np.ndarray | None = None

    def _state_of(self, obs: Any, info: dict[str, Any]) -> np.ndarray:
        state = info.get(self.state_key, obs) if isinstance(info, dict) else obs
        return np.asarray(state, dtype=np.float64).reshape(-1)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the env and remember the first state."""
        obs, info = self.env.reset(**kwargs)
        self._state = self._state_of(obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Step the env; the reward is the learned r of the state the action was taken in."""
        if self._state is None:
            raise SoaprlError("call reset() before step()")
        r = float(self._w @ self.reward.spec(self._state))
        obs, base, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info["baseline_reward"] = base
        info["learned_reward"] = r
        self._state = self._state_of(obs, info)
        return obs, r, terminated, truncated, info
