"""Learning curves: many independent policy-search runs, each a pure function of config + seed.

:func:`run_training` is the unit a sweep runner (local pool or Ray) calls: it takes a
:class:`TrainConfig` and a run index and returns a :class:`RunResult`, touching no global
state. Run ``i`` draws all its randomness from ``SeedSequence(seed, spawn_key=(i,))``, which is
child ``i`` of ``SeedSequence(seed).spawn(n)`` for any n, so a run's curve depends on neither
the number of runs nor the number of workers. :func:`train` spreads runs over processes.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.rl.loop import run_policy_search
from soaprl.rl.rollout import Rollout
from soaprl.rl.search import METHODS, CEMConfig, PowerConfig, RestartConfig, make_search
from soaprl.task import get_task

#: Environment variables that pin BLAS/OpenMP pools to one thread in worker processes
#: (multi-threaded BLAS made small batched matmuls 5x slower on this machine).

#: Default settings per method (both tuned on the baseline/nominal benchmark, docs/rl.md).
DEFAULT_SEARCH: dict[str, dict[str, Any]] = {
    "power": asdict(PowerConfig()),
    "cem": asdict(CEMConfig()),
}


@dataclass(frozen=True)
class TrainConfig:
    """One learning curve's settings: task, scenario, reward, search, budget and seed."""

    scenario: str = "nominal"
    """Transfer scenario name (one of the task's :attr:`~soaprl.task.Task.scenarios`)."""
    reward: dict[str, Any] | None = None
    """A :meth:`LinearReward.to_dict` body, or None for the baseline (+1 per step)."""
    reward_name: str = "baseline"
    """Label of the reward in results (``baseline``, ``soap``, a file name...)."""
    init_theta: tuple[float, ...] | None = None
    """Policy reuse: the flat weights the search starts from (None = zeros)."""
    method: str = "power"
    """Policy search: ``power`` or ``cem``."""
    search: dict[str, Any] = field(default_factory=dict)
    """Overrides of the method's settings (:data:`DEFAULT_SEARCH`)."""
    restart_patience: int = 100
    """Episodes without progress (while the best rollout still fails) before a restart."""
    restart_tol: float = 0.1
    """Progress below this fraction of the return spread counts as none."""
    episodes: int = 1000
    """Episodes (exploration rollouts) per run."""
    eval_every: int = 10
    """Evaluate the mean policy without exploration after every this many episodes."""
    max_steps: int = 5000
    """Step cap of an episode."""
    seed: int = 0
    """Root seed; run i uses SeedSequence(seed, spawn_key=(i,))."""
    task: str = "cartpole"
    """Task name or task-file path (:func:`soaprl.task.get_task`)."""

    def __post_init__(self) -> None:
        get_task(self.task).scenario(self.scenario)
        if self.method not in METHODS:
            raise SoaprlError(f"unknown search method {self.method!r}; choose from "
                              f"{', '.join(METHODS)}")
        if self.episodes < 1:
            raise SoaprlError(f"--episodes must be >= 1, got {self.episodes}")
        if self.eval_every < 1:
            raise SoaprlError(f"eval_every must be >= 1, got {self.eval_every}")
        if self.max_steps < 1:
            raise SoaprlError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.seed < 0:
            raise SoaprlError(f"--seed must be >= 0, got {self.seed}")

    @property
    def search_options(self) -> dict[str, Any]:
        """The method's defaults with this config's overrides."""
        return {**DEFAULT_SEARCH[self.method], **self.search}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (with the resolved search options)."""
        d = asdict(self)
        d["init_theta"] = None if self.init_theta is None else list(self.init_theta)
        d["search"] = self.search_options
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        if data.get("init_theta") is not None:
            data["init_theta"] = tuple(float(v) for v in data["init_theta"])
        return cls(**data)

    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON of everything that shapes a run's numbers."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def run_key(self, run_index: int) -> str:
        """Key of run ``run_index``: hash of (config hash, index); a sweep skips known keys."""
        return hashlib.sha256(f"{self.config_hash()}:{run_index}".encode()).hexdigest()[:32]


@dataclass(frozen=True)
class RunResult:
    """One run's learning curve and final policy."""

    run_index: int
    """Which run of the config (its seed is SeedSequence(seed, spawn_key=(run_index,)))."""
    key: str
    """:meth:`TrainConfig.run_key` of this run."""
    steps: np.ndarray
    """(episodes,) steps balanced by each exploration rollout."""
    returns: np.ndarray
    """(episodes,) return of each rollout under the optimized reward."""
    eval_episodes: np.ndarray
    """Episodes done before each evaluation of the mean policy (0, N, 2N, ..., episodes)."""
    eval_steps: np.ndarray
    """Steps balanced by the mean policy at those points."""
    eval_returns: np.ndarray
    """Its return under the optimized reward."""
    final_theta: np.ndarray
    """The mean policy's weights at the end."""
    restarts: int
    """How often the search restarted."""
    wall_time: float
    """Seconds this run took."""

    def summary(self, last: int = 100) -> dict[str, Any]:
        """Scalars for printing: mean steps of the last ``last`` episodes, final evaluation."""
        return {
            "run": self.run_index,
            "mean_steps_last": float(self.steps[-last:].mean()),
            "final_eval_steps": int(self.eval_steps[-1]),
            "restarts": self.restarts,
        }


def reward_from_config(config: TrainConfig) -> LinearReward | None:
    """The LinearReward a config optimizes (None = baseline), checked against the task."""
    if config.reward is None:
        return None
    task = get_task(config.task)
    reward = LinearReward.from_dict(config.reward)
    reward.check_task(task.name)
    return reward


def make_rollout(config: TrainConfig) -> Rollout:
    """The episode runner of a config's task, scenario and reward.

    The task's own compiled rollout where it has one, else the generic gymnasium rollout.
    """
    task = get_task(config.task)
    scenario = task.scenario(config.scenario)
    reward = reward_from_config(config)
    if task.make_rollout is not None:
        return task.make_rollout(dict(scenario.env_options), reward=reward, max_steps=config.max_steps)
    from soaprl.rl.gym_rollout import GymRollout

    return GymRollout(task, dict(scenario.env_options), reward=reward, max_steps=config.max_steps)


def initial_theta(config: TrainConfig, n_params: int) -> np.ndarray:
    """Where the search starts: the reused policy's weights or zeros."""
    if config.init_theta is None:
        return np.zeros(n_params)
    theta = np.asarray(config.init_theta, dtype=np.float64)
    if theta.shape != (n_params,) or not np.all(np.isfinite(theta)):
        raise SoaprlError(
            f"the initial policy has {theta.size} weights, the task's policy needs {n_params}"
        )
    return theta


def run_training(config: TrainConfig, run_index: int) -> RunResult:
    """Run ``config.episodes`` episodes of policy search for run ``run_index`` (pure)."""
    if run_index < 0:
        raise SoaprlError(f"run index must be >= 0, got {run_index}")
    start = time.perf_counter()
    rollout = make_rollout(config)
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(run_index,)))
    search = make_search(
        config.method,
        initial_theta(config, rollout.n_params),
        config.search_options,
        RestartConfig(config.restart_patience, config.restart_tol),
    )
    curves = run_policy_search(rollout, search, config.episodes, rng, eval_every=config.eval_every)
    return RunResult(
        run_index=run_index,
        key=config.run_key(run_index),
        steps=curves.steps,
        returns=curves.returns,
        eval_episodes=curves.eval_episodes,
        eval_steps=curves.eval_steps,
        eval_returns=curves.eval_returns,
        final_theta=curves.final_theta,
        restarts=curves.restarts,
        wall_time=time.perf_counter() - start,
    )


def train(
    config: TrainConfig,
    run_indices: Iterable[int],
    *,
    workers: int = 1,
    runner: Callable[[TrainConfig, int], RunResult] = run_training,
) -> Iterator[RunResult]:
    """Yield the results of the given runs as they finish, on ``workers`` processes.

    The runs go through :class:`soaprl.executors.LocalExecutor`: in this process,
    in order, with one worker; on spawned workers with BLAS pinned to one thread otherwise.
    """
    from functools import partial

    from soaprl.executors import LocalExecutor

    indices = list(run_indices)
    if workers < 1:
        raise SoaprlError(f"--workers must be >= 1, got {workers}")
    for _, result in LocalExecutor(workers).run(partial(runner, config), indices):
        yield result
