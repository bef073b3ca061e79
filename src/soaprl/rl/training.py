"""Learning curves: many independent policy-search runs, each a pure function of config + seed.

`run_training` is the unit a job runner (local pool or Ray) calls: it takes a
`TrainConfig` and a run index and returns a [`RunResult`][soaprl.rl.training.RunResult], touching no global
state. Run ``i`` draws all its randomness from ``SeedSequence(seed, spawn_key=(i,))``, which is
child ``i`` of ``SeedSequence(seed).spawn(n)`` for any n, so a run's curve depends on neither
the number of runs nor the number of workers. Every task goes through the same loop
(`soaprl.rl.loop.run_policy_search`); only the rollout differs: the task's compiled one
([`soaprl.task.Task.make_rollout`][soaprl.task.Task.make_rollout]) or the generic gymnasium rollout.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.rl.loop import run_policy_search
from soaprl.rl.rollout import Rollout
from soaprl.rl.search import (
    METHODS,
    POWER_KEYS,
    CEMConfig,
    PowerConfig,
    RestartConfig,
    make_search,
)
from soaprl.store.results import canonical
from soaprl.task import get_task

#: RL engines: the built-in policy search over linear RBF policies (PoWER/CEM), or a
#: stable-baselines3 algorithm on a neural policy (`soaprl.rl.sb3_engine`).
ENGINES = ("linear", "sb3-sac", "sb3-ppo")

#: Default settings per method (both tuned on the cart-pole's baseline/nominal benchmark,
#: docs/rl.md); a task's `search_defaults` override them.
DEFAULT_SEARCH: dict[str, dict[str, Any]] = {
    "power": asdict(PowerConfig()),
    "cem": asdict(CEMConfig()),
}

#: Reuse runs (``init_theta`` given) explore with the search's initial sigma and its floor
#: times this, relative to a run from scratch (`TrainConfig.reuse_exploration`).
#: Chosen from benchmarks/reuse_protocol.py (docs/rl.md, "Reusing a taught policy").
REUSE_EXPLORATION = 0.3

#: ``sigma = "auto"``: the initial exploration moves the action by about this much (standard
#: deviation, in the policy's [-1, 1] units) at the states where the features are most
#: concentrated (`auto_sigma`). 0.5 is what the cart-pole's hand-tuned sigma = 3 gives on its grid.
AUTO_ACTION_SIGMA = 0.5
#: ``sigma_min = "auto"``: the floor as a share of the initial sigma (the methods' defaults' ratio).
AUTO_SIGMA_MIN = {"power": 0.1, "cem": 0.5 / 3.0}


def auto_sigma(spec: Any, states: int = 512) -> float:
    """The per-weight sigma whose exploration moves the action by `AUTO_ACTION_SIGMA`.

    With eps ~ N(0, sigma^2 I) on the weights, the action at state s moves by sigma |f(s)|
    (standard deviation). |f(s)| depends on the features: about 0.17 on the cart-pole's
    normalized 4-D grid, 0.045 on a 6-D grid of 3 centres, near 0.3 on additive ones; so
    sigma = AUTO_ACTION_SIGMA / q95(|f(s)|) over ``states`` states drawn uniformly in the box of
    the feature centres (a fixed seed: the rule is a function of the spec alone).
    """
    rng = np.random.default_rng(0)
    x = np.zeros((states, spec.state_size))
    for i, d in enumerate(spec.dims):
        c = spec.centers[i]
        x[:, d] = rng.uniform(min(c), max(c), size=states)
    f = spec.batch(x)
    norm = float(np.quantile(np.sqrt(np.einsum("ij,ij->i", f, f)), 0.95))
    if not norm > 0:
        raise SoaprlError("sigma = auto: the policy's features vanish over their own box")
    return AUTO_ACTION_SIGMA / norm


@dataclass(frozen=True)
class TrainConfig:
    """One learning curve's settings: task, scenario, reward, search, budget and seed."""

    task: str = "cartpole"
    """Task name or task-file path ([`soaprl.task.get_task`][soaprl.task.get_task])."""
    scenario: str | None = None
    """Scenario name (one of the task's [`scenarios`][soaprl.task.Task.scenarios]; None: the first)."""
    reward: dict[str, Any] | None = None
    """A [`LinearReward.to_dict`][soaprl.objectives.reward.LinearReward.to_dict] body, or None for the env's
    own reward (the baseline)."""
    reward_name: str = "baseline"
    """Label of the reward in results (``baseline``, ``soap``, a file name...)."""
    init_theta: tuple[float, ...] | None = None
    """Policy reuse: the flat weights the search starts from (None = zeros)."""
    method: str = "power"
    """Policy search: ``power`` or ``cem``."""
    search: dict[str, Any] = field(default_factory=dict)
    """Overrides of the method's settings (`DEFAULT_SEARCH`, then the task's)."""
    restart_patience: int = 100
    """Episodes without progress (while the best rollout still fails) before a restart."""
    restart_tol: float = 0.1
    """Progress below this fraction of the return spread counts as none."""
    episodes: int = 1000
    """Episodes (exploration rollouts) per run."""
    eval_every: int = 10
    """Evaluate the mean policy without exploration after every this many episodes."""
    max_steps: int | None = None
    """Step cap of an episode (None: the task's)."""
    roll_out_start: bool | None = None
    """Roll the start out unperturbed as the first episode (None: on for reuse runs, which
    so keep the taught policy's rollout in the search's memory; else the task's default)."""
    reuse_exploration: float | None = None
    """Reuse runs only: the initial exploration (sigma and sigma_min) times this, relative to a
    run from scratch (None: `REUSE_EXPLORATION`)."""
    rollout_options: dict[str, Any] = field(default_factory=dict)
    """Keyword options of the task's rollout factory (e.g. the arm's ``policy`` parameterization)."""
    seed: int = 0
    """Root seed; run i uses SeedSequence(seed, spawn_key=(i,))."""
    engine: str = "linear"
    """``linear`` (policy search, ``method``) or ``sb3-sac``/``sb3-ppo`` (``search`` then holds
    SB3 settings, see `soaprl.rl.sb3_engine`)."""
    init_actor: dict[str, Any] | None = None
    """SB3 engines: a taught neural policy as the actor's start, ``{"arch":
    MLPArch.to_dict(), "theta": [flat parameters]}`` (`soaprl.neural`); None: from scratch."""

    def __post_init__(self) -> None:
        task = get_task(self.task)
        task.scenario(self.scenario)
        if self.engine not in ENGINES:
            raise SoaprlError(f"unknown engine {self.engine!r}; choose from {', '.join(ENGINES)}")
        if self.engine != "linear":
            from soaprl.rl.sb3_engine import require_sb3

            require_sb3(self.engine)
            if self.init_theta is not None:
                raise SoaprlError(f"the {self.engine} engine trains a neural policy from scratch or "
                                  "from a taught network (D-COACH); a linear taught policy starts "
                                  "the linear engine only")
        elif self.init_actor is not None:
            raise SoaprlError("a taught neural policy (D-COACH) starts the sb3 engines: "
                              "--engine sb3-sac or sb3-ppo")
        if self.method not in METHODS:
            raise SoaprlError(f"unknown search method {self.method!r}; choose from "
                              f"{', '.join(METHODS)}")
        for name, value in (("episodes", self.episodes), ("eval_every", self.eval_every)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise SoaprlError(f"--{name.replace('_', '-')} must be an integer >= 1, got {value!r}")
        if self.max_steps is not None and (not isinstance(self.max_steps, int) or self.max_steps < 1):
            raise SoaprlError(f"max_steps must be an integer >= 1, got {self.max_steps!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise SoaprlError(f"--seed must be an integer >= 0, got {self.seed!r}")
        scale = self.reuse_exploration
        if scale is not None and (isinstance(scale, bool) or not isinstance(scale, int | float)
                                  or not (0 < scale < float("inf"))):
            raise SoaprlError(f"reuse_exploration must be a positive number, got {scale!r}")
        if self.engine == "linear" and self.method == "power":
            check_consensus(self.search_options.get("consensus", 0.0), self.reward, task)

    @property
    def search_options(self) -> dict[str, Any]:
        """The method's defaults, then the task's, then this config's overrides."""
        task = get_task(self.task)
        if self.engine != "linear":
            from soaprl.rl.sb3_engine import DEFAULTS

            return {**DEFAULTS[self.engine], **self.search}
        return {**DEFAULT_SEARCH[self.method], **dict(task.search_defaults.get(self.method, {})),
                **self.search}

    @property
    def exploration_scale(self) -> float:
        """Factor on the initial exploration: `reuse_exploration` for reuse runs, else 1."""
        if self.init_theta is None or self.engine != "linear":
            return 1.0
        return float(REUSE_EXPLORATION if self.reuse_exploration is None else self.reuse_exploration)

    @property
    def run_search_options(self) -> dict[str, Any]:
        """`search_options` as the search runs them: ``"auto"`` sigmas resolved
        (`resolved_sigma`), then sigma and sigma_min times `exploration_scale` (the recorded
        config keeps the unscaled options)."""
        options = self.search_options
        if self.engine == "linear":
            options = {**options, **self.resolved_sigma()}
        scale = self.exploration_scale
        if scale != 1.0:
            options = {**options, "sigma": options["sigma"] * scale,
                       "sigma_min": options["sigma_min"] * scale}
        return options

    def resolved_sigma(self) -> dict[str, float]:
        """``sigma`` and ``sigma_min`` as numbers, ``"auto"`` resolved (docs/rl.md, "Exploration").

        ``sigma = "auto"`` is `auto_sigma` of the task's policy features; from a taught policy
        (``init_theta``) it is at most the rms of the taught weights (before `exploration_scale`),
        so exploration stays relative to the weights it perturbs. ``sigma_min = "auto"`` is
        `AUTO_SIGMA_MIN` of that sigma.
        """
        options = self.search_options
        sigma, floor = options.get("sigma"), options.get("sigma_min")
        if sigma != "auto" and floor != "auto":
            return {}
        base = auto_sigma(get_task(self.task).policy_features())
        if self.init_theta is not None:
            rms = float(np.sqrt(np.mean(np.square(self.init_theta))))
            if rms > 0:
                base = min(base, rms)
        out: dict[str, float] = {}
        if sigma == "auto":
            out["sigma"] = base
        elif not isinstance(sigma, int | float) or isinstance(sigma, bool):
            raise SoaprlError(f"sigma must be a positive number or 'auto', got {sigma!r}")
        if floor == "auto":
            out["sigma_min"] = AUTO_SIGMA_MIN[self.method] * float(out.get("sigma", sigma))
        return out

    @property
    def start_rolled_out(self) -> bool:
        """Whether the first episode rolls out the start: the config's; else on for reuse runs
        (the reuse protocol: the taught policy's own rollout enters the search's memory); else
        the task's."""
        if self.roll_out_start is not None:
            return bool(self.roll_out_start)
        if self.init_theta is not None:
            return True
        return bool(get_task(self.task).roll_out_start)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict with the resolved search options and the task's identity."""
        d = asdict(self)
        d["init_theta"] = None if self.init_theta is None else list(self.init_theta)
        d["search"] = self.search_options
        task_search = get_task(self.task).search_defaults.get(self.method, {})
        off = {f.name: f.default for f in fields(PowerConfig)}
        for flag in POWER_KEYS:
            if flag in d["search"] and d["search"][flag] == off[flag] and flag not in task_search:
                # Off where the task leaves it off: not recorded (configs from before it keep
                # their hash); off against a task that turns it on is recorded, so from_dict
                # keeps it off.
                d["search"] = {k: v for k, v in d["search"].items() if k != flag}
        d["scenario"] = get_task(self.task).scenario(self.scenario).name
        d["roll_out_start"] = self.start_rolled_out
        d["task_hash"] = get_task(self.task).source_hash
        if self.init_theta is None or self.engine != "linear":
            del d["reuse_exploration"]  # only reuse runs have it (scratch configs keep their hash)
        else:
            d["reuse_exploration"] = self.exploration_scale
        if self.engine == "linear" and self.resolved_sigma():
            d["sigma_resolved"] = self.resolved_sigma()  # only for "auto" (other hashes unchanged)
        if self.engine == "linear":
            del d["engine"]  # so configs (and results keys) from before engines keep their hash
        if self.init_actor is None:
            del d["init_actor"]  # only runs from a taught network have it (other hashes unchanged)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """Inverse of `to_dict` (a task file's hash is checked against the file)."""
        data = dict(data)
        recorded_hash = data.pop("task_hash", None)
        data.pop("sigma_resolved", None)  # recomputed from the spec
        if data.get("init_theta") is not None:
            data["init_theta"] = tuple(float(v) for v in data["init_theta"])
        try:
            config = cls(**data)
        except TypeError as exc:
            raise SoaprlError(f"bad training config: {exc}") from None
        task = get_task(config.task)
        task.check_identity({"task": task.name, "task_hash": recorded_hash}, "this training config")
        return config

    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON of everything that shapes a run's numbers."""
        return hashlib.sha256(canonical(self.to_dict()).encode()).hexdigest()

    def run_key(self, run_index: int) -> str:
        """Key of run ``run_index``: hash of (config hash, index)."""
        return hashlib.sha256(f"{self.config_hash()}:{run_index}".encode()).hexdigest()[:32]


@dataclass(frozen=True)
class RunResult:
    """One run's two learning curves and final policy."""

    run_index: int
    """Which run of the config (its seed is SeedSequence(seed, spawn_key=(run_index,)))."""
    key: str
    """`TrainConfig.run_key` of this run."""
    steps: np.ndarray
    """(episodes,) length of each exploration rollout (steps balanced, on the cart-pole)."""
    returns: np.ndarray
    """(episodes,) return of each rollout under the optimized reward."""
    env_returns: np.ndarray
    """(episodes,) return of each rollout under the env's own reward."""
    eval_episodes: np.ndarray
    """Episodes done before each evaluation of the mean policy (0, N, 2N, ..., episodes)."""
    eval_steps: np.ndarray
    """Length of the mean policy's episode at those points."""
    eval_returns: np.ndarray
    """Its return under the optimized reward."""
    eval_env_returns: np.ndarray
    """Its return under the env's own reward."""
    final_theta: np.ndarray
    """The mean policy's weights at the end."""
    restarts: int
    """How often the search restarted."""
    wall_time: float
    """Seconds this run took."""

    _ARRAYS = ("steps", "returns", "env_returns", "eval_episodes", "eval_steps", "eval_returns",
               "eval_env_returns", "final_theta")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (what the results store keeps)."""
        d: dict[str, Any] = {k: getattr(self, k).tolist() for k in self._ARRAYS}
        d.update(run=self.run_index, key=self.key, restarts=int(self.restarts),
                 seconds=float(self.wall_time))
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunResult:
        """Inverse of [`to_dict`][soaprl.rl.training.RunResult.to_dict]."""
        ints = {"steps", "eval_episodes", "eval_steps"}
        arrays = {k: np.asarray(data[k], dtype=np.int64 if k in ints else np.float64) for k in cls._ARRAYS}
        return cls(run_index=int(data["run"]), key=str(data["key"]), restarts=int(data["restarts"]),
                   wall_time=float(data["seconds"]), **arrays)

    def summary(self, last: int = 100) -> dict[str, Any]:
        """Scalars for printing: means of the last ``last`` episodes, the final evaluation."""
        return {
            "run": self.run_index,
            "mean_steps_last": float(self.steps[-last:].mean()),
            "mean_env_return_last": float(self.env_returns[-last:].mean()),
            "final_eval_steps": int(self.eval_steps[-1]),
            "final_eval_env_return": float(self.eval_env_returns[-1]),
            "restarts": self.restarts,
        }


def check_consensus(consensus: Any, reward: dict[str, Any] | None, task: Any) -> None:
    """Refuse, in one line, PoWER's ``consensus`` out of [0, 1] or where it cannot be judged: a learned reward
    without an ensemble, or a task whose own compiled rollout scores no ensemble (the env's
    reward is exact: nothing to agree on, so ``consensus`` leaves it alone)."""
    if isinstance(consensus, bool) or not isinstance(consensus, int | float) or not (
            0 <= consensus <= 1):
        raise SoaprlError(f"consensus must be a share from 0 to 1, got {consensus!r}")
    if not consensus or reward is None:
        return
    if "ensemble" not in reward:
        raise SoaprlError(f"consensus {consensus:g} needs a reward with an ensemble: soaprl "
                          "learn-reward SESSION --ensemble 32 (or --consensus 0)")
    if task.make_rollout is not None:
        raise SoaprlError(f"consensus: the {task.name} task's compiled rollout scores no reward "
                          "ensemble; it runs on tasks with the generic gymnasium rollout")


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
    max_steps = config.max_steps if config.max_steps is not None else task.max_steps
    if task.make_rollout is not None:
        try:
            return task.make_rollout(dict(scenario.env_options), reward=reward, max_steps=max_steps,
                                     **config.rollout_options)
        except TypeError as exc:
            raise SoaprlError(f"bad rollout options for {task.name}: {exc}") from None
    from soaprl.rl.gym_rollout import GymRollout

    return GymRollout(task, dict(scenario.env_options), reward=reward, max_steps=max_steps,
                      **config.rollout_options)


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
    if config.engine != "linear":
        from soaprl.rl.sb3_engine import run_sb3

        curves = run_sb3(config, run_index, reward_from_config(config))
    else:
        rollout = make_rollout(config)
        rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(run_index,)))
        search = make_search(
            config.method,
            initial_theta(config, rollout.n_params),
            config.run_search_options,
            RestartConfig(config.restart_patience, config.restart_tol),
        )
        curves = run_policy_search(rollout, search, config.episodes, rng,
                                   eval_every=config.eval_every,
                                   roll_out_start=config.start_rolled_out)
    return RunResult(
        run_index=run_index,
        key=config.run_key(run_index),
        steps=curves.steps,
        returns=curves.returns,
        env_returns=curves.env_returns,
        eval_episodes=curves.eval_episodes,
        eval_steps=curves.eval_steps,
        eval_returns=curves.eval_returns,
        eval_env_returns=curves.eval_env_returns,
        final_theta=curves.final_theta,
        restarts=curves.restarts,
        wall_time=time.perf_counter() - start,
    )


def run_training_many(config: TrainConfig, run_indices: Iterable[int]) -> list[RunResult]:
    """The runs ``run_indices`` of ``config``, through the task's batch path where it has one.

    [`soaprl.task.Task.train_batch`][soaprl.task.Task.train_batch] (the cart-pole multiplexes its runs onto
    SIMD lanes) returns what ``[run_training(config, i) for i in run_indices]`` returns up to
    round-off, much faster; tasks without one, and non-linear engines, run one by one.
    """
    return run_training_pairs([(config, int(i)) for i in run_indices])


def run_training_pairs(pairs: Sequence[tuple[TrainConfig, int]]) -> list[RunResult]:
    """Runs of several configs, through each task's batch path where it has one; in order."""
    pairs = [(c, int(i)) for c, i in pairs]
    results: list[RunResult | None] = [None] * len(pairs)
    by_task: dict[str, list[int]] = {}
    for j, (config, _) in enumerate(pairs):
        batch = get_task(config.task).train_batch
        if batch is not None and config.engine == "linear":
            by_task.setdefault(config.task, []).append(j)
        else:
            results[j] = run_training(*pairs[j])
    for task, members in by_task.items():
        out = get_task(task).train_batch([pairs[j] for j in members])
        for j, result in zip(members, out, strict=True):
            results[j] = result
    return results  # type: ignore[return-value]
