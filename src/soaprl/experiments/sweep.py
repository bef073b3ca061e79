"""The sweep runner: teaching stages first, then every RL run, skipping what is already done.

Jobs go through an :class:`~soaprl.executors.Executor`; each finished job is
committed to the results file at once, so a killed sweep loses only the jobs in flight.
The curves' runs are spread evenly over the teacher seeds (run j uses seed j mod n), and run
j of every curve shares the RL seed [rl.seed, j] (common random numbers across rewards).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.executors import Executor
from soaprl.experiments.config import Curve, ExperimentConfig
from soaprl.experiments.jobs import teaching_payload, train_payload
from soaprl.experiments.runner import JobRunner
from soaprl.experiments.store import SweepStore, job_key


@dataclass(frozen=True)
class CurveResult:
    """All runs of one curve."""

    curve: Curve
    """What was trained."""
    steps: np.ndarray
    """(runs, episodes) steps balanced (the task measure)."""
    returns: np.ndarray
    """(runs, episodes) return under the optimized reward."""
    eval_steps: np.ndarray
    """(runs, evaluations) steps balanced by the mean policy without exploration."""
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
    """Teaching-stage result per teacher seed."""


def _reward_hash(path: Path) -> str:
    # Hash the reward's content, not the file: its header names the package version.
    from soaprl.objectives.reward import LinearReward

    body = LinearReward.load(path).to_dict()
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _teaching_dir(out: Path, payload: dict[str, Any]) -> Path:
    name = f"{payload['task']}-{payload['teacher']}-seed{payload['seed']}-{job_key(payload)[:10]}"
    return out / "teaching" / name


def run_sweep(
    configs: Sequence[ExperimentConfig],
    out: Path,
    executor: Executor,
    *,
    show_progress: bool = True,
    stats: dict[str, Any] | None = None,
) -> list[ExperimentResult]:
    """Run (or finish) every experiment into ``out``; returns the collected results.

    ``stats``, if given, receives how many jobs ran, how many were already done, and the
    seconds the jobs that ran took (summed over workers).
    """
    out = Path(out)
    store = SweepStore(out / "results.db")
    try:
        runner = JobRunner(store, executor, show_progress)
        teach_jobs: dict[tuple, dict[str, Any]] = {}
        for cfg in configs:
            t = cfg.teaching
            for seed in t.seeds:
                payload = teaching_payload(cfg.task, t.teacher, seed, t.init_states, t.max_episodes)
                key = job_key(payload)
                teach_jobs[(cfg.name, seed)] = {
                    "key": key, "payload": payload, "files": {"out": str(_teaching_dir(out, payload))},
                }
        runner.run(list(teach_jobs.values()), "teaching")
        train_jobs: dict[tuple, dict[str, Any]] = {}
        teaching: dict[tuple, dict[str, Any]] = {}
        for (name, seed), job in teach_jobs.items():
            teaching[(name, seed)] = {**store.get(job["key"]), "dir": job["files"]["out"]}
        for cfg in configs:
            seeds = cfg.teaching.seeds
            for ci, curve in enumerate(cfg.curves):
                for j in range(cfg.rl.runs):
                    tseed = seeds[j % len(seeds)]
                    tres = teaching[(cfg.name, tseed)]
                    tdir = Path(tres["dir"])
                    reward_file = None if curve.reward == "baseline" else tdir / tres["rewards"][curve.reward]
                    policy_file = tdir / tres["policy_session"] if curve.reuse else None
                    payload = train_payload(
                        task=cfg.task, reward=curve.reward,
                        reward_hash=None if reward_file is None else _reward_hash(reward_file),
                        teacher_seed=tseed, scenario=curve.scenario, reuse=curve.reuse,
                        episodes=cfg.rl.episodes, method=cfg.rl.method, eval_every=cfg.rl.eval_every,
                        seed=[cfg.rl.seed, j],
                        policy_hash=tres["session_hashes"][-1] if curve.reuse else None,
                    )
                    train_jobs[(cfg.name, ci, j)] = {
                        "key": job_key(payload), "payload": payload,
                        "files": {"reward": None if reward_file is None else str(reward_file),
                                  "policy_session": None if policy_file is None else str(policy_file)},
                    }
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
                    eval_steps=np.array([r["eval_steps"] for r in rows], dtype=float),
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
