"""The stable-baselines3 engines: SAC or PPO on a neural policy, curves like the built-in engine.

``TrainConfig(engine="sb3-sac" | "sb3-ppo")`` runs here instead of the policy search
(`soaprl.rl.training.run_training` dispatches). What is the same as the built-in
engine, so one results store and one figure compare engines:

- the env is the task's scenario env (``task.make_env`` with the scenario's options, capped
  at ``max_steps``), rewarded by the learned reward through
  [`LearnedRewardVecEnv`][soaprl.vec_wrappers.LearnedRewardVecEnv] (or the env's own reward: the baseline);
- **executed curve**: every finished training episode (its length, its return under the
  optimized reward, its env return), ``episodes`` of them;
- **evaluated curve**: the deterministic policy (``predict(deterministic=True)``) rolled out
  once from the scenario's start state on a separate env after 0, k, 2k, ..., ``episodes``
  training episodes (k = ``eval_every``);
- run i is seeded from ``SeedSequence(seed, spawn_key=(i,))``, as every run is.

What differs: the policy is a neural network, so ``RunResult.final_theta`` is empty
(the network is not stored: SB3's own save format pickles, which the house avoids) and
``restarts`` is 0. Settings are SB3's keyword arguments (`DEFAULTS`, overridden by
``TrainConfig.search``), plus ``net_arch`` and ``n_envs``.

This module imports stable-baselines3 only when a run starts, so soaprl works without it;
`require_sb3` turns its absence into a one-line error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError

if TYPE_CHECKING:
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.loop import SearchCurves
    from soaprl.rl.training import TrainConfig

#: Engine name -> stable-baselines3 algorithm class name.
ALGORITHMS = {"sb3-sac": "SAC", "sb3-ppo": "PPO"}

#: Default settings per engine: SB3's defaults, except smaller networks and, for PPO, a
#: shorter rollout so that short runs (tens of episodes) still update the policy.
DEFAULTS: dict[str, dict[str, Any]] = {
    "sb3-sac": {
        "learning_rate": 1e-3, "buffer_size": 100_000, "learning_starts": 100, "batch_size": 256,
        "tau": 0.005, "gamma": 0.99, "train_freq": 1, "gradient_steps": 1, "ent_coef": "auto",
        "net_arch": [64, 64], "n_envs": 1,
    },
    "sb3-ppo": {
        "learning_rate": 3e-4, "n_steps": 512, "batch_size": 64, "n_epochs": 10, "gamma": 0.99,
        "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0, "net_arch": [64, 64], "n_envs": 1,
    },
}


def require_sb3(engine: str) -> None:
    """A one-line error when stable-baselines3 is not installed."""
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise SoaprlError(f"the {engine} engine needs stable-baselines3: "
                          "install soaprl[sb3] (pip install 'soaprl[sb3]')") from None


def _make_env(config: TrainConfig) -> Callable[[], gym.Env]:
    from soaprl.task import get_task

    task = get_task(config.task)
    options = {**task.default_env_options, **dict(task.scenario(config.scenario).env_options)}

    def make() -> gym.Env:
        try:
            env = task.make_env(**options)
        except TypeError as exc:
            raise SoaprlError(f"bad env options for {task.name}: {exc}") from None
        if config.max_steps is not None:
            env = gym.wrappers.TimeLimit(env, config.max_steps)
        return env

    return make


def _step_cap(config: TrainConfig, env: gym.Env) -> int:
    from soaprl.task import get_task

    for cap in (config.max_steps, get_task(config.task).max_steps,
                getattr(env.spec, "max_episode_steps", None) if env.spec else None):
        if cap is not None:
            return int(cap)
    raise SoaprlError("the env declares no step cap; set max_steps")


def evaluate(model: Any, env: gym.Env, reward: Any, cap: int) -> tuple[int, float, float]:
    """One deterministic episode from the env's start: (steps, optimized return, env return)."""
    obs, info = env.reset()
    steps, ret, env_ret = 0, 0.0, 0.0
    while steps < cap:
        state = np.asarray(info.get("state", obs), dtype=np.float64)
        action, _ = model.predict(obs, deterministic=True)
        obs, r_env, terminated, truncated, info = env.step(action)
        env_ret += float(r_env)
        ret += float(reward(state)) if reward is not None else float(r_env)
        steps += 1
        if terminated or truncated:
            break
    if reward is not None and reward.absorbing:
        ret += reward.scale * reward.w_abs * (cap - steps)  # the absorbing steps up to the cap
    return steps, ret, env_ret


def actor_layers(model: Any) -> list[Any]:
    """The actor's linear layers, input to output: SAC's latent_pi then mu; PPO's policy net
    then action_net (the deterministic action is tanh of SAC's last layer, PPO's clipped)."""
    import torch

    policy = model.policy
    if hasattr(policy, "actor"):  # SAC
        body, head = policy.actor.latent_pi, policy.actor.mu
    else:  # PPO
        body, head = policy.mlp_extractor.policy_net, policy.action_net
    return [m for m in body if isinstance(m, torch.nn.Linear)] + [head]


def load_actor(model: Any, arch: Any, theta: np.ndarray) -> None:
    """Put a taught MLP's weights (`soaprl.neural.MLPPolicy.theta` order) into the actor."""
    import torch

    layers = actor_layers(model)
    shapes = [(arch.sizes[i + 1], arch.sizes[i]) for i in range(len(arch.sizes) - 1)]
    if [tuple(m.weight.shape) for m in layers] != shapes:
        raise SoaprlError(f"the taught network {arch.sizes} does not fit the actor "
                          f"{[tuple(m.weight.shape) for m in layers]}")
    start = 0
    with torch.no_grad():
        for m in layers:
            for p in (m.weight, m.bias):
                n = p.numel()
                p.copy_(torch.from_numpy(theta[start:start + n].reshape(p.shape)).to(p.dtype))
                start += n
    if start != theta.size:
        raise SoaprlError(f"the taught network has {theta.size} parameters, the actor {start}")


def run_sb3(config: TrainConfig, run_index: int, reward: LinearReward | None) -> SearchCurves:
    """Train run ``run_index`` of ``config`` under ``reward`` (None: the env's); both curves.

    A pure function of the config and the run index, like the linear engine's runs.
    """
    require_sb3(config.engine)
    if reward is not None and reward.spec.action_size:
        raise SoaprlError(f"the {config.engine} engine runs rewards over states; this reward's "
                          "features read the action too: train it with the linear engine")
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper

    from soaprl.rl.loop import SearchCurves, evaluation_points
    from soaprl.vec_wrappers import LearnedRewardVecEnv

    options = dict(config.search_options)
    net_arch = list(options.pop("net_arch"))
    n_envs = int(options.pop("n_envs"))
    if n_envs < 1:
        raise SoaprlError(f"n_envs must be >= 1, got {n_envs}")
    make = _make_env(config)
    eval_env = make()
    cap = _step_cap(config, eval_env)
    seed = int(np.random.SeedSequence(config.seed, spawn_key=(run_index,)).generate_state(1)[0] >> 1)

    class EpisodeLog(VecEnvWrapper):
        """The executed curve: each finished training episode's length and both returns."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self.episodes: list[tuple[int, float, float]] = []
            self._len = np.zeros(venv.num_envs, dtype=np.int64)
            self._ret = np.zeros(venv.num_envs)
            self._env = np.zeros(venv.num_envs)

        def reset(self) -> Any:
            self._len[:] = 0
            self._ret[:] = 0.0
            self._env[:] = 0.0
            return self.venv.reset()

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            for i, info in enumerate(infos):
                self._len[i] += 1
                # Returns in float64 from the infos (SB3 hands rewards on as float32).
                self._ret[i] += info.get("learned_reward", float(rewards[i]))
                self._env[i] += info.get("baseline_reward", float(rewards[i]))
                if dones[i]:
                    self.episodes.append((int(self._len[i]), float(self._ret[i]), float(self._env[i])))
                    self._len[i], self._ret[i], self._env[i] = 0, 0.0, 0.0
            return obs, rewards, dones, infos

    venv: Any = DummyVecEnv([make] * n_envs)
    if reward is not None:
        venv = LearnedRewardVecEnv(venv, reward)
    log = EpisodeLog(venv)
    algorithm = {"SAC": SAC, "PPO": PPO}[ALGORITHMS[config.engine]]
    policy_kwargs: dict[str, Any] = {"net_arch": net_arch}
    if config.init_actor is not None:
        # The taught network is the actor's start: its shape decides the actor's.
        from soaprl.neural import MLPArch

        arch = MLPArch.from_dict(config.init_actor["arch"])
        policy_kwargs = {"net_arch": list(arch.hidden),
                         "activation_fn": torch.nn.ReLU if arch.activation == "relu" else torch.nn.Tanh}
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # many one-thread workers fill the cores (see executors)
    try:
        try:
            model = algorithm("MlpPolicy", log, seed=seed, device="cpu", verbose=0,
                              policy_kwargs=policy_kwargs, **options)
        except TypeError as exc:
            raise SoaprlError(f"bad {config.engine} setting: {exc}") from None
        if config.init_actor is not None:
            load_actor(model, arch, np.asarray(config.init_actor["theta"], dtype=np.float64))
        # SB3's default logger makes an empty SB3-<timestamp> folder in the temp dir per run.
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))
        eval_at = evaluation_points(config.episodes, config.eval_every)
        evals: list[tuple[int, float, float]] = [evaluate(model, eval_env, reward, cap)]

        class Stop(BaseCallback):
            """Evaluate at the evaluation points; stop after ``episodes`` training episodes."""

            def _on_step(self) -> bool:
                done = min(len(log.episodes), config.episodes)
                # Several envs can finish at once (PPO, n_envs > 1): one evaluation per point.
                while len(evals) < len(eval_at) and eval_at[len(evals)] <= done:
                    evals.append(evaluate(self.model, eval_env, reward, cap))
                return done < config.episodes

        model.learn(total_timesteps=config.episodes * cap + 1, callback=Stop())
    finally:
        torch.set_num_threads(threads)
    executed = log.episodes[: config.episodes]
    if len(executed) < config.episodes or len(evals) < len(eval_at):
        raise SoaprlError(f"{config.engine} stopped after {len(executed)} of {config.episodes} episodes")
    steps, returns, env_returns = (np.asarray(v) for v in zip(*executed, strict=True))
    if reward is not None:
        # The wrapper paid the shifted per-step reward; its constant makes these the returns.
        returns = returns + reward.step_weights(cap)[1]
    e_steps, e_returns, e_env = (np.asarray(v) for v in zip(*evals, strict=True))
    return SearchCurves(
        steps=steps.astype(np.int64), returns=returns.astype(np.float64),
        env_returns=env_returns.astype(np.float64), measured_returns=None,
        eval_episodes=np.asarray(eval_at, dtype=np.int64), eval_steps=e_steps.astype(np.int64),
        eval_returns=e_returns.astype(np.float64), eval_env_returns=e_env.astype(np.float64),
        final_theta=np.zeros(0), restarts=0,
    )
