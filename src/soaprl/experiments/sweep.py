"""The sweep runner: teaching stages first, then every RL run, skipping what is already done.

Jobs go through an `Executor`; each finished job is
committed to the results file at once, so a killed sweep loses only the jobs in flight.
The curves' runs are spread evenly over the teacher seeds (run j uses seed j mod n), and run
j of every curve uses RL run index j (common random numbers across rewards).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.executors import Executor
from soaprl.experiments.config import BOULARIAS_REWARDS, VARIANT_REWARDS, Curve, ExperimentConfig
from soaprl.experiments.jobs import teaching_payload, train_payload
from soaprl.experiments.runner import JobRunner, Progress
from soaprl.store.results import ResultsStore, job_key


@dataclass(frozen=True)
class CurveResult:
    """All runs of one curve: the executed rollouts and the evaluated mean policy."""

    curve: Curve
    """What was trained."""
    steps: np.ndarray
    """(runs, episodes) length of each executed rollout (steps balanced, on the cart-pole)."""
    returns: np.ndarray
    """(runs, episodes) return under the optimized reward."""
    env_returns: np.ndarray
    """(runs, episodes) return under the env's own reward (the task measure)."""
    eval_episodes: np.ndarray
    """(evaluations,) episodes done before each evaluation of the mean policy."""
    eval_steps: np.ndarray
    """(runs, evaluations) length of the mean policy's episode without exploration."""
    eval_env_returns: np.ndarray
    """(runs, evaluations) its return under the env's own reward."""
    teacher_seeds: tuple[int, ...]
    """Teacher seed of each run."""


@dataclass(frozen=True)
class ExperimentResult:
    """One figure's results."""

    config: ExperimentConfig
    """The experiment."""
    curves: tuple[CurveResult, ...]
    """One per configured curve, in order."""
    teaching: dict[int, dict[str, Any]]
    """Teaching-stage result per teacher seed (with its folder under ``dir``)."""


def teaching_jobs(cfg: ExperimentConfig, out: Path) -> dict[int, dict[str, Any]]:
    """The teaching job of every teacher seed of ``cfg``, writing under ``out/teaching``."""
    t = cfg.teaching
    variants = [n for n in (*VARIANT_REWARDS, *BOULARIAS_REWARDS) if any(c.reward == n for c in cfg.curves)]
    jobs = {}
    for seed in t.seeds:
        payload = teaching_payload(cfg.task, t.teacher, t.runs(seed), t.learners, t.teach_options(),
                                   variants)
        key = job_key(payload)
        name = f"{Path(cfg.task).stem}-{t.teacher}-seed{seed}-{key[:10]}"
        jobs[seed] = {"key": key, "payload": payload, "files": {"out": str(out / "teaching" / name)}}
    return jobs


def curve_config(cfg: ExperimentConfig, curve: Curve, teaching: dict[str, Any]) -> Any:
    """The `TrainConfig` of a curve's runs on one teacher seed."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig
    from soaprl.store.sessions import read_session

    tdir = Path(teaching["dir"])
    reward = None
    if curve.reward != "baseline":
        loaded = LinearReward.load(tdir / teaching["rewards"][curve.reward])
        if loaded.identity_hash() != teaching["reward_hashes"][curve.reward]:
            raise SoaprlError(f"{tdir}: reward {curve.reward} changed since teaching; use a fresh --out")
        reward = loaded.to_dict()
    init_theta = None
    if curve.reuse:
        session = read_session(tdir / teaching["policy_session"], with_steps=False)
        init_theta = tuple(float(v) for v in session.policy_theta.reshape(-1))
    return TrainConfig(
        task=cfg.task, scenario=curve.scenario, reward=reward, reward_name=curve.reward,
        init_theta=init_theta, method=cfg.rl.method, search=dict(cfg.rl.search),
        episodes=cfg.rl.episodes, eval_every=cfg.rl.eval_every, seed=cfg.rl.seed,
        roll_out_start=cfg.rl.roll_out_start, rollout_options=dict(cfg.rl.rollout_options),
        reuse_exploration=cfg.rl.reuse_exploration,
    )


def run_sweep(
    configs: Sequence[ExperimentConfig],
    out: Path,
    executor: Executor,
    *,
    progress: Progress | None = None,
    stats: dict[str, Any] | None = None,
    recompute: bool = False,
) -> list[ExperimentResult]:
    """Run (or finish) every experiment into ``out``; returns the collected results.

    Teaching stages run first (one job per teacher seed), then every RL run. The curves' runs
    are spread evenly over the teacher seeds (run j uses seed j mod n), and run j of every
    curve uses RL run index j (common random numbers across rewards). ``stats``, if given,
    receives how many jobs ran, how many were already done, and the seconds the jobs took.
    """
    out = Path(out)
    store = ResultsStore(out / "results.db")
    try:
        runner = JobRunner(store, executor, progress, recompute=recompute)
        teach_jobs = {(cfg.name, seed): job for cfg in configs
                      for seed, job in teaching_jobs(cfg, out).items()}
        runner.run(list(teach_jobs.values()), "teaching")
        teaching = {k: {**store.get(j["key"]), "dir": j["files"]["out"]} for k, j in teach_jobs.items()}
        train_jobs: dict[tuple, dict[str, Any]] = {}
        for cfg in configs:
            seeds = cfg.teaching.seeds
            for ci, curve in enumerate(cfg.curves):
                by_seed = {s: curve_config(cfg, curve, teaching[(cfg.name, s)]) for s in seeds}
                for j in range(cfg.rl.runs):
                    payload = train_payload(by_seed[seeds[j % len(seeds)]], j)
                    train_jobs[(cfg.name, ci, j)] = {"key": job_key(payload), "payload": payload,
                                                     "files": {}}
        runner.run(list(train_jobs.values()), "RL runs")
        results = []
        for cfg in configs:
            curves = []
            for ci, curve in enumerate(cfg.curves):
                rows = [store.get(train_jobs[(cfg.name, ci, j)]["key"]) for j in range(cfg.rl.runs)]
                curves.append(CurveResult(
                    curve=curve,
                    steps=np.array([r["steps"] for r in rows], dtype=float),
                    returns=np.array([r["returns"] for r in rows], dtype=float),
                    env_returns=np.array([r["env_returns"] for r in rows], dtype=float),
                    eval_episodes=np.array(rows[0]["eval_episodes"] if rows else [], dtype=int),
                    eval_steps=np.array([r["eval_steps"] for r in rows], dtype=float),
                    eval_env_returns=np.array([r["eval_env_returns"] for r in rows], dtype=float),
                    teacher_seeds=tuple(cfg.teaching.seeds[j % len(cfg.teaching.seeds)]
                                        for j in range(cfg.rl.runs)),
                ))
            results.append(ExperimentResult(
                config=cfg, curves=tuple(curves),
                teaching={s: teaching[(cfg.name, s)] for s in cfg.teaching.seeds},
            ))
        if stats is not None:
            used = {j["key"] for j in (*teach_jobs.values(), *train_jobs.values())}
            stats.update(runner.stats, all_job_seconds=store.seconds(used))
        return results
    finally:
        store.close()
