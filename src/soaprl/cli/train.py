"""`soaprl train TASK`: learning curves of policy search under a learned or the env's reward."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError

DEFAULT_OUT = Path("runs") / "results.db"


def load_init_theta(path: Path, task: Any) -> np.ndarray:
    """Policy reuse: flat weights from a session file (its taught policy) or a policy JSON."""
    from soaprl.features import RBFSpec

    spec = task.policy_features()
    if not path.exists():
        raise SoaprlError(f"{path}: no such file")
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory, not a session or policy file")
    if path.suffix == ".json":
        from soaprl.policy import LinearPolicy

        policy = LinearPolicy.load(path)
        if not policy.spec.same_as(spec):
            raise SoaprlError(f"{path}: the policy's features do not match the {task.name} task's")
        theta = policy.theta
    else:
        from soaprl.store.sessions import read_session

        session = read_session(path, with_steps=False)
        task.check_identity({"task": session.task, "task_hash": session.config.get("task_hash")},
                            f"{path}")
        if session.policy_theta is None:
            raise SoaprlError(f"{path}: session has no finished episode, so no taught policy")
        recorded = session.config.get("policy_features")
        if isinstance(recorded, dict) and not RBFSpec.from_dict(recorded).same_as(spec):
            raise SoaprlError(f"{path}: the session's policy features do not match the {task.name} "
                              "task's")
        theta = session.policy_theta
    theta = np.asarray(theta, dtype=np.float64)
    if not np.all(np.isfinite(theta)):
        raise SoaprlError(f"{path}: the taught policy has non-finite weights")
    return theta.reshape(-1)


def build_config(
    task: str,
    reward: str,
    scenario: str | None,
    init_policy: Path | None,
    episodes: int,
    seed: int,
    method: str,
    eval_every: int,
) -> Any:
    """Validate the options into a :class:`~soaprl.rl.training.TrainConfig` (one-line errors)."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig
    from soaprl.task import get_task

    spec_task = get_task(task)
    chosen = spec_task.scenario(scenario)
    reward_body = None
    reward_name = "baseline"
    if reward != "baseline":
        path = Path(reward)
        if path.is_dir():
            raise SoaprlError(f"{path}: is a directory, not a reward file")
        loaded = LinearReward.load(path, task=spec_task.name)
        reward_body = loaded.to_dict()
        reward_name = loaded.method
    init_theta = None
    if init_policy is not None:
        if not chosen.reuse:
            raise SoaprlError(f"--init-policy cannot start scenario {chosen.name!r}: "
                              "the taught policy does not fit its action space")
        init_theta = tuple(float(v) for v in load_init_theta(init_policy, spec_task))
    return TrainConfig(
        task=task,
        scenario=chosen.name,
        reward=reward_body,
        reward_name=reward_name,
        init_theta=init_theta,
        method=method,
        episodes=episodes,
        eval_every=eval_every,
        seed=seed,
    )


def summarize(config: Any, results: list[Any], last: int) -> dict[str, Any]:
    """Means over runs of the executed and the evaluated curves' ends."""
    from soaprl.task import get_task

    cap = config.max_steps or get_task(config.task).max_steps
    summary = {
        "mean_steps_last": float(np.mean([r.steps[-last:].mean() for r in results])),
        "mean_env_return_first": float(np.mean([r.env_returns[:last].mean() for r in results])),
        "mean_env_return_last": float(np.mean([r.env_returns[-last:].mean() for r in results])),
        "mean_final_eval_steps": float(np.mean([r.eval_steps[-1] for r in results])),
        "mean_final_eval_env_return": float(np.mean([r.eval_env_returns[-1] for r in results])),
        "std_final_eval_env_return": float(np.std([r.eval_env_returns[-1] for r in results])),
        "restarts": int(sum(r.restarts for r in results)),
    }
    if cap is not None:
        summary["final_eval_at_cap"] = int(sum(int(r.eval_steps[-1] >= cap) for r in results))
    return summary


@app.command()
def train(
    task: str = typer.Argument(..., metavar="TASK", help="A registered task (soaprl tasks) or a task file."),
    reward: str = typer.Option("baseline", metavar="REWARD.json|baseline",
                               help="Reward file (JSON) or 'baseline' (the env's own reward)."),
    scenario: str = typer.Option(None, metavar="NAME",
                                 help="Scenario of the task (default: its first; see soaprl tasks)."),
    init_policy: Path = typer.Option(
        None, metavar="SESSION.db|POLICY.json",
        help="Start from a taught policy: a session file or a policy JSON."
    ),
    runs: int = typer.Option(50, metavar="N", help="Independent runs (seeds)."),
    episodes: int = typer.Option(1000, metavar="N", help="Episodes per run."),
    seed: int = typer.Option(0, metavar="S",
                             help="Root seed; run i uses SeedSequence(seed, spawn_key=(i,))."),
    workers: int = typer.Option(None, metavar="K",
                                help="Processes (default: all cores, at most one per run)."),
    method: str = typer.Option("power", metavar="power|cem", help="Policy search: power or cem."),
    eval_every: int = typer.Option(10, metavar="N", help="Evaluate the mean policy every N episodes."),
    out: Path = typer.Option(DEFAULT_OUT, metavar="RESULTS.db",
                             help="Results file (SQLite); finished runs are skipped."),
    force: bool = typer.Option(False, "--force", help="Recompute runs stored by another engine version."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Run policy search on TASK under a reward; store both learning curves of every run."""
    from soaprl.cli.progress import ConsoleProgress
    from soaprl.executors import cap_workers
    from soaprl.experiments.jobs import train_runs

    if runs < 1:
        raise SoaprlError(f"--runs must be >= 1, got {runs}")
    config = build_config(task, reward, scenario, init_policy, episodes, seed, method, eval_every)
    capped = cap_workers(workers, runs)
    if workers is not None and capped < workers:
        err_console.print(f"note: {capped} worker processes (one per core, at most one per run), "
                          f"not {workers}")
    workers = capped
    start = time.perf_counter()
    results, stats = train_runs(config, runs, workers=workers, out=out, progress=ConsoleProgress(),
                                recompute=force)
    wall = time.perf_counter() - start
    # The paper averages the last 100 of 1000 episodes; shorter runs average their last quarter.
    last = max(1, min(100, episodes // 4))
    summary = {
        "task": config.task, "scenario": config.scenario, "reward": config.reward_name,
        "reward_file": None if reward == "baseline" else str(reward),
        "init_policy": None if init_policy is None else str(init_policy),
        "method": method, "runs": runs, "episodes": episodes, "seed": seed, "workers": workers,
        "skipped": stats["skipped"], "out": str(out), "config_hash": config.config_hash(),
        "window": last, **summarize(config, results, last), "wall_time_s": wall,
    }
    at_cap = summary.get("final_eval_at_cap")
    human = (
        f"{runs} runs x {episodes} episodes, {config.scenario}, reward {config.reward_name}: "
        f"env return over the last {last} executed episodes {summary['mean_env_return_last']:.4g}; "
        f"mean policy at the end {summary['mean_final_eval_env_return']:.4g}"
        + (f" (at the step cap in {at_cap}/{runs} runs)" if at_cap is not None else "")
        + f"; {summary['skipped']} runs already stored; {wall:.1f} s; results in {out}"
    )
    emit(summary, as_json, human)
