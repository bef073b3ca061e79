"""The two kinds of job every study is made of: a teaching stage and one RL run. JSON in and out.

A job's payload holds everything that decides its numbers (and so its key); ``files`` holds
where to read and write, which does not change the numbers. Both are task-agnostic: the task
is named in the payload (a registered name or a task file, with the file's hash).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.task import _jsonable, get_task

#: The learned rewards a teaching stage produces: SOAP online, then the IRL baselines.
REWARD_NAMES_LEARNED = ("soap", "reirl", "reirlp")
#: soaprl's variant rewards (`soaprl.experiments.config.VARIANT_REWARDS`), each learned
#: in batch from the teaching stage's sessions: name -> (learner, the settings that make the
#: variant, over the base learner's ``[teaching.learners]`` options). ``soap-abs`` is batch SOAP
#: with the update the sessions were taught with, plus the absorbing end.
VARIANT_LEARNERS: dict[str, tuple[str, dict[str, Any]]] = {
    "bt": ("bt", {"green_light": True, "absorbing": False}),
    "soap-abs": ("soap", {"absorbing": True}),
    "reirl-abs": ("reirl", {"absorbing": True}),
    "reirlp-abs": ("reirlp", {"absorbing": True}),
    "bt-abs": ("bt", {"green_light": True, "absorbing": True}),
    "reirl-boularias": ("reirl-boularias", {}),
    "reirlp-boularias": ("reirlp-boularias", {}),
}


def teaching_payload(
    task: str,
    teacher: str,
    runs: Sequence[Mapping[str, Any]],
    learners: Mapping[str, Mapping[str, Any]] | None = None,
    teach_options: Mapping[str, Any] | None = None,
    variants: Sequence[str] = (),
) -> dict[str, Any]:
    """The payload of one teaching stage: chained SOAP runs, then the IRL learners on all of them.

    Each run is ``{"seed": int, "max_episodes": int, "env_options": {...}}``; run k + 1 starts
    with the SOAP weights run k ended with (the paper's chained runs). ``variants`` names the
    `VARIANT_LEARNERS` rewards to learn too (none: the payload, and so its key, is the
    paper's stage alone).
    """
    unknown = sorted(set(variants) - set(VARIANT_LEARNERS))
    if unknown:
        raise SoaprlError(f"unknown variant reward {unknown[0]!r}; choose from {', '.join(VARIANT_LEARNERS)}")
    extra = {"variants": [n for n in VARIANT_LEARNERS if n in set(variants)]} if variants else {}
    return {
        "kind": "teach",
        "task": str(task),
        "task_hash": get_task(task).source_hash,
        "teacher": teacher,
        "runs": [{"seed": int(r["seed"]), "max_episodes": int(r["max_episodes"]),
                  "env_options": _jsonable(dict(r.get("env_options", {})))} for r in runs],
        "learners": {k: _jsonable(dict(v)) for k, v in (learners or {}).items()},
        "teach_options": _jsonable(dict(teach_options or {})),
        **extra,
    }


def _env_options(options: Mapping[str, Any]) -> dict[str, Any]:
    # JSON turned tuples into lists; env constructors take either, but keys must match the
    # options recorded in sessions, which are tuples.
    return {k: tuple(v) if isinstance(v, list) else v for k, v in options.items()}


def run_teaching(job: dict[str, Any]) -> dict[str, Any]:
    """Teach the chained runs, learn REIRL, REIRLp and the payload's variants from all of them;
    save the rewards.

    Also rolls each run's taught policy out once without the teacher on its teaching env and
    records the env's return (how good the taught policy is on its own).
    """
    from soaprl.objectives.learners import get_learner
    from soaprl.policy import LinearPolicy
    from soaprl.teaching import TeachConfig, run_episode, teach

    t0 = time.time()
    p, out = job["payload"], Path(job["files"]["out"])
    task = get_task(p["task"])
    task.check_identity({"task": task.name, "task_hash": p.get("task_hash")}, "this teaching job")
    # Work in a private directory and move it into place at the end: a killed job leaves no
    # half-written stage, and two sweeps teaching the same stage never touch each other's files.
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=_mkdir(out.parent)))
    reward, sessions, episodes, solved, policy_returns, extras = None, [], [], [], [], []
    for k, run in enumerate(p["runs"], start=1):
        env_options = _env_options(run["env_options"])
        cfg = TeachConfig(task=p["task"], teacher=p["teacher"], seed=run["seed"],
                          max_episodes=run["max_episodes"], env_options=env_options,
                          **dict(p.get("teach_options", {})))
        r = teach(cfg, work / f"run{k}.db", init_reward=reward)
        reward = r.reward
        sessions.append(r.session)
        episodes.append(len(r.session.episodes))
        solved.append(bool(r.solved))
        extras.append([dict(ep.extra) for ep in r.session.episodes])
        env = task.make_env(**{**task.default_env_options, **env_options})
        alone = run_episode(env, LinearPolicy(r.policy.spec, r.policy.theta.copy()), None, None, 0)
        policy_returns.append(float(alone.baseline_return))
    rewards = {"soap": reward}
    for name in ("reirl", "reirlp"):
        options = p.get("learners", {}).get(name)
        rewards[name] = get_learner(name, options).learn(sessions, task.reward_features())
    for name in p.get("variants", []):
        learner, fixed = VARIANT_LEARNERS[name]
        options = {**p.get("learners", {}).get(learner, {}), **fixed}
        rewards[name] = get_learner(learner, options).learn(sessions, task.reward_features())
    files, hashes, diagnostics = {}, {}, {}
    for name, rw in rewards.items():
        files[name] = str(rw.save(work / f"reward-{name}.json").name)
        hashes[name] = rw.identity_hash()
        diagnostics[name] = rw.config.get("diagnostics")
    try:
        os.rename(work, out)
    except OSError:
        # Already there: an earlier or concurrent run of this same deterministic job.
        shutil.rmtree(work, ignore_errors=True)
    return {
        "episodes": episodes,
        "solved": solved,
        "policy_returns": policy_returns,
        "extras": extras,
        "rewards": files,
        "reward_hashes": hashes,
        "reward_diagnostics": diagnostics,
        "policy_session": f"run{len(sessions)}.db",
        "session_hashes": [s.content_hash for s in sessions],
        "seconds": time.time() - t0,
    }


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def train_payload(config: Any, run: int) -> dict[str, Any]:
    """The payload of one RL run: the whole `TrainConfig` and its index."""
    return {"kind": "train", "config": config.to_dict(), "run": int(run)}


def run_train(job: dict[str, Any]) -> dict[str, Any]:
    """One RL run: `soaprl.rl.training.run_training`; JSON-ready curves."""
    from soaprl.rl.training import TrainConfig, run_training

    p = job["payload"]
    return run_training(TrainConfig.from_dict(p["config"]), int(p["run"])).to_dict()


def run_train_batch(job: dict[str, Any]) -> dict[str, Any]:
    """Many RL runs in one call (``kind = train-batch``), through the tasks' batch paths.

    The payload lists the train payloads; the results come back in the same order, each as
    its own job would have returned it (the runner stores them under their own keys).
    """
    from soaprl.rl.training import TrainConfig, run_training_pairs

    start = time.time()
    pairs = [(TrainConfig.from_dict(p["config"]), int(p["run"])) for p in job["payload"]["jobs"]]
    results = [r.to_dict() for r in run_training_pairs(pairs)]
    return {"results": results, "seconds": time.time() - start}


def train_jobs(config: Any, runs: Sequence[int]) -> list[dict[str, Any]]:
    """Jobs for the given runs of one training config (``soaprl train`` and the sweeps)."""
    from soaprl.store.results import job_key

    jobs = []
    for i in runs:
        payload = train_payload(config, i)
        jobs.append({"key": job_key(payload), "payload": payload, "files": {}})
    return jobs


def train_runs(
    config: Any,
    runs: Sequence[int] | int,
    *,
    workers: int | None = 1,
    out: str | Path | None = None,
    progress: Any = None,
    recompute: bool = False,
) -> tuple[list[Any], dict[str, Any]]:
    """Run (or read back) runs of one training config; returns their results and job stats.

    With ``out`` the runs go through the results store there: finished runs are read back,
    concurrent callers claim runs so none is computed twice. Without it they are computed
    and returned only. Either way every run is `run_train` on the same payload.
    """
    from soaprl.executors import LocalExecutor, cap_workers
    from soaprl.experiments.runner import JobRunner, execute_jobs
    from soaprl.rl.training import RunResult
    from soaprl.store.results import ResultsStore

    indices = list(range(runs)) if isinstance(runs, int) else [int(i) for i in runs]
    jobs = train_jobs(config, indices)
    executor = LocalExecutor(cap_workers(workers, len(jobs)))
    what = f"train {config.to_dict()['scenario']} / {config.reward_name}"
    if out is None:
        if progress is not None:
            progress.start(what, len(jobs), 0)
        results: dict[str, Any] = {}
        try:
            for job, result, _ in execute_jobs(executor, jobs):
                results[job["key"]] = result
                if progress is not None:
                    progress.advance()
        finally:
            if progress is not None:
                progress.end()
        stats = {"ran": len(jobs), "skipped": 0}
        return [RunResult.from_dict(results[j["key"]]) for j in jobs], stats
    with ResultsStore(out) as store:
        runner = JobRunner(store, executor, progress, recompute=recompute)
        runner.run(jobs, what)
        return [RunResult.from_dict(store.get(j["key"])) for j in jobs], dict(runner.stats)
