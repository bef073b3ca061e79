"""`LearnedRewardVecEnv`: the learned reward for a batch of stable-baselines3 envs at once.

The vectorized twin of [`soaprl.wrappers.LearnedReward`][soaprl.wrappers.LearnedReward] (same convention: the
reward of step t is r(s_t) = w . phi(s_t) on the state the action was taken in, the env's own
reward kept in ``info["baseline_reward"]``). Each ``step_wait`` evaluates the features of
all envs' states in one batched call
([`soaprl.objectives.reward.LinearReward.batch`][soaprl.objectives.reward.LinearReward.batch]) instead of one
call per env.

Needs stable-baselines3 (``pip install 'soaprl[sb3]'``): this module imports it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward


def _task_of(venv: VecEnv) -> str | None:
    """The soaprl task of the first env (None for an env that is not a soaprl env)."""
    try:
        return venv.get_attr("soaprl_task", [0])[0]
    except Exception:  # an env without the attribute, or a wrapper that cannot say
        return None


class LearnedRewardVecEnv(VecEnvWrapper):
    """Replace a VecEnv's rewards by ``reward`` of the states the actions were taken in.

    The state of env i is ``info[state_key]`` when that env reports it (soaprl envs report
    their exact float64 state there), else its observation. After an automatic reset the
    next state is the new episode's first one (SB3 keeps its info in ``reset_infos``).
    """

    def __init__(self, venv: VecEnv, reward: LinearReward, *, state_key: str = "state") -> None:
        from soaprl.wrappers import check_reward_env

        check_reward_env(venv, reward, "LearnedRewardVecEnv", VecEnv, task_of=_task_of)
        super().__init__(venv)
        shape = getattr(venv.observation_space, "shape", None)
        if shape is None or len(shape) != 1 or shape[0] != reward.spec.state_size:
            raise SoaprlError(
                f"the reward's features are over a {reward.spec.state_size}-entry state, the "
                f"envs observe shape {shape}"
            )
        self.reward = reward
        self.state_key = state_key
        self._states: np.ndarray | None = None

    def _state(self, obs: np.ndarray, info: Any) -> np.ndarray:
        state = info.get(self.state_key, obs) if isinstance(info, dict) else obs
        return np.asarray(state, dtype=np.float64).reshape(-1)

    def reset(self) -> Any:
        """Reset every env and remember the first states."""
        obs = self.venv.reset()
        infos = getattr(self.venv, "reset_infos", None) or [{}] * self.num_envs
        self._states = np.stack([self._state(obs[i], infos[i]) for i in range(self.num_envs)])
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Pass the actions on."""
        self.venv.step_async(actions)

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every env; rewards are r of the states the actions were taken in."""
        if self._states is None:
            raise SoaprlError("call reset() before step()")
        # All envs' features in one call; an absorbing end pays shifted weights (LinearReward.step_reward).
        learned = self.reward.step_reward(self._states)
        obs, base, dones, infos = self.venv.step_wait()
        reset_infos = getattr(self.venv, "reset_infos", None) or [{}] * self.num_envs
        states = np.empty_like(self._states)
        for i, info in enumerate(infos):
            info["baseline_reward"] = float(base[i])
            info["learned_reward"] = float(learned[i])
            # A finished env has already been reset: its next state is the new episode's first.
            states[i] = self._state(obs[i], reset_infos[i] if dones[i] else info)
        self._states = states
        return obs, learned.astype(np.float32), dones, infos
