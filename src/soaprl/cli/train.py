"""`soaprl train TASK`: learning curves of policy search under a learned or baseline reward."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError

DEFAULT_OUT = Path("runs") / "results.db"


def load_init_theta(path: Path, task: str) -> np.ndarray:
    """Policy reuse: flat weights from a session file (its taught policy) or a policy JSON."""
    from soaprl.features import RBFSpec
    from soaprl.task import get_task

    spec = get_task(task).policy_features()
    if not path.exists():
        raise SoaprlError(f"{path}: no such file")
    if path.suffix == ".json":
        from soaprl.policy import LinearPolicy

        policy = LinearPolicy.load(path)
        if not policy.spec.same_as(spec):
            raise SoaprlError(f"{path}: the policy's features do not match the {task} task's")
        theta = policy.theta
    else:
        from soaprl.store.sessions import read_session

        session = read_session(path, with_steps=False)
        if session.task != task:
            raise SoaprlError(f"{path}: session is for task {session.task!r}, not {task!r}")
        if session.policy_theta is None:
            raise SoaprlError(f"{path}: session has no finished episode, so no taught policy")
        recorded = session.config.get("policy_features")
        if isinstance(recorded, dict) and not RBFSpec.from_dict(recorded).same_as(spec):
            raise SoaprlError(f"{path}: the session's policy features do not match the {task} "
                              "task's")
        theta = session.policy_theta
    theta = np.asarray(theta, dtype=np.float64)
    if theta.size != spec.n_features or not np.all(np.isfinite(theta)):
        raise SoaprlError(
            f"{path}: taught policy has {theta.size} weights, the {task} policy needs "
            f"{spec.n_features}"
        )
    return theta.reshape(-1)


def build_config(
    task: str,
    reward: str,
    scenario: str,
    init_policy: Path | None,
    episodes: int,
    seed: int,
    method: str,
    eval_every: int,
) -> Any:
    """Validate the options into a :class:`TrainConfig` (one-line errors)."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig
    from soaprl.task import get_task

    get_task(task).scenario(scenario)
    reward_body = None
    reward_name = "baseline"
    if reward != "baseline":
        loaded = LinearReward.load(Path(reward), task=task)
        reward_body = loaded.to_dict()
        reward_name = loaded.method
    init_theta = None
    if init_policy is not None:
        init_theta = tuple(float(v) for v in load_init_theta(init_policy, task))
    return TrainConfig(
        scenario=scenario,
        reward=reward_body,
        reward_name=reward_name,
        init_theta=init_theta,
        method=method,
        episodes=episodes,
        eval_every=eval_every,
        seed=seed,
        task=task,
    )


@app.command()
def train(
    task: str = typer.Argument(..., help="Task: cartpole or visual-servo."),
    reward: str = typer.Option("baseline", help="Reward file (JSON) or 'baseline'."),
    scenario: str = typer.Option(
        "nominal", help="cartpole: nominal, cart-position, cart-velocity, heavy-pole, heavy-cart; "
        "visual-servo: locked-arm (A1 + A4 locked, A3 + A6 active) or taught-joints."
    ),
    init_policy: Path = typer.Option(
        None, help="Start from a taught policy: a session file or a policy JSON."
    ),
    runs: int = typer.Option(50, help="Independent runs (seeds)."),
    episodes: int = typer.Option(1000, help="Episodes per run."),
    seed: int = typer.Option(0, help="Root seed; run i uses SeedSequence(seed, spawn_key=(i,))."),
    workers: int = typer.Option(None, help="Processes (default: all cores)."),
    method: str = typer.Option("power", help="Policy search: power or cem."),
    eval_every: int = typer.Option(10, help="Evaluate the mean policy every N episodes."),
    out: Path = typer.Option(DEFAULT_OUT, help="Results file (SQLite); finished runs are skipped."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Run policy search on TASK under a reward; store the learning curves."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from soaprl.results import ResultsStore
    from soaprl.rl.training import train as run_all

    if runs < 1:
        raise SoaprlError(f"--runs must be >= 1, got {runs}")
    if workers is None:
        workers = max(1, os.cpu_count() or 1)
    if workers < 1:
        raise SoaprlError(f"--workers must be >= 1, got {workers}")
    if task == "visual-servo":
        _train_visual_servo(reward, scenario, init_policy, runs, episodes, seed, workers, method,
                            out, as_json)
        return
    config = build_config(task, reward, scenario, init_policy, episodes, seed, method, eval_every)
    start = time.perf_counter()
    with ResultsStore(out) as store:
        done = store.done_keys(config)
        todo = [i for i in range(runs) if config.run_key(i) not in done]
        with Progress(
            TextColumn("[bold]train[/] {task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=err_console,
            transient=as_json,
        ) as progress:
            bar = progress.add_task(f"{scenario} / {config.reward_name}", total=runs,
                                    completed=runs - len(todo))
            for result in run_all(config, todo, workers=workers):
                store.write_run(config, result)
                progress.advance(bar)
        stored = [r.result for r in store.read_runs(config) if r.result.run_index < runs]
    wall = time.perf_counter() - start
    last = min(100, episodes)
    mean_last = float(np.mean([r.steps[-last:].mean() for r in stored]))
    solved = sum(int(r.eval_steps[-1] >= config.max_steps) for r in stored)
    summary = {
        "task": task,
        "scenario": scenario,
        "reward": config.reward_name,
        "reward_file": None if reward == "baseline" else str(reward),
        "init_policy": None if init_policy is None else str(init_policy),
        "method": method,
        "runs": runs,
        "episodes": episodes,
        "seed": seed,
        "workers": workers,
        "skipped": runs - len(todo),
        "out": str(out),
        "config_hash": config.config_hash(),
        "mean_steps_last_100": mean_last,
        "final_eval_solved": solved,
        "mean_final_eval_steps": float(np.mean([r.eval_steps[-1] for r in stored])),
        "restarts": int(sum(r.restarts for r in stored)),
        "wall_time_s": wall,
    }
    human = (
        f"{runs} runs x {episodes} episodes, {scenario}, reward {config.reward_name}: "
        f"mean steps over the last {last} episodes {mean_last:.0f}, final mean policy "
        f"balances {config.max_steps} steps in {solved}/{runs} runs "
        f"({summary['skipped']} runs already stored; {wall:.1f} s); results in {out}"
    )
    emit(summary, as_json, human)


#: Visual-servo scenarios: the transfer setting of the paper, and the taught joints themselves.
VS_SCENARIOS = ("locked-arm", "taught-joints")


def _train_visual_servo(
    reward: str, scenario: str, init_policy: Path | None, runs: int, episodes: int, seed: int,
    workers: int, method: str, out: Path, as_json: bool,
) -> None:
    """`soaprl train visual-servo`: RL runs on the arm, stored in the sweep results format."""
    from soaprl.executors import LocalExecutor
    from soaprl.experiments.runner import JobRunner
    from soaprl.experiments.store import SweepStore, job_key
    from soaprl.objectives.reward import LinearReward
    from soaprl.task import get_task
    from soaprl.tasks.visual_servo.rollout import VS_ROLL_OUT_START
    from soaprl.tasks.visual_servo.task import TEACH_ENV_OPTIONS, TRANSFER_ENV_OPTIONS

    if scenario == "nominal":
        scenario = "locked-arm"
    if scenario not in VS_SCENARIOS:
        choices = ", ".join(VS_SCENARIOS)
        raise SoaprlError(f"unknown scenario {scenario!r} for visual-servo; choose from {choices}")
    if init_policy is not None:
        raise SoaprlError("--init-policy is for the cart-pole; the arm's taught joints are locked")
    if out == DEFAULT_OUT:
        out = DEFAULT_OUT.with_name("results-visual-servo.db")
    if episodes < 1:
        raise SoaprlError(f"--episodes must be >= 1, got {episodes}")
    task = get_task("visual-servo")
    body = None
    name = "baseline"
    if reward != "baseline":
        loaded = LinearReward.load(Path(reward), task="visual-servo", spec=task.reward_features())
        body, name = loaded.to_dict(), loaded.method
    env_options = dict(TRANSFER_ENV_OPTIONS if scenario == "locked-arm" else TEACH_ENV_OPTIONS)
    env_options = {k: list(v) if isinstance(v, tuple) else v for k, v in env_options.items()}
    jobs = []
    for i in range(runs):
        # The transfer RL's policy: 4 gains on the image error (docs/visual_servo.md), with
        # the start policy rolled out first, as in the reproduction.
        payload = {"kind": "train-visual-servo", "reward": body, "env_options": env_options,
                   "episodes": episodes, "seed": [seed, i], "method": method, "policy": "p",
                   "roll_out_start": bool(VS_ROLL_OUT_START.get("p", False))}
        jobs.append({"key": job_key(payload), "payload": payload, "files": {}})
    start = time.perf_counter()
    store = SweepStore(out)
    try:
        runner = JobRunner(store, LocalExecutor(workers), show_progress=True)
        runner.run(jobs, f"train visual-servo, reward {name}")
        results = [store.get(j["key"]) for j in jobs]
    finally:
        store.close()
    first = [float(np.mean(r["baseline_returns"][:10])) for r in results]
    last = [float(np.mean(r["baseline_returns"][-10:])) for r in results]
    improved = sum(b > a + 0.1 * abs(a) for a, b in zip(first, last, strict=True))
    summary = {
        "task": "visual-servo", "scenario": scenario, "reward": name,
        "reward_file": None if reward == "baseline" else str(reward), "method": method,
        "runs": runs, "episodes": episodes, "seed": seed, "workers": workers,
        "skipped": runner.stats["skipped"], "out": str(out),
        "mean_baseline_return_first_10": float(np.mean(first)),
        "mean_baseline_return_last_10": float(np.mean(last)),
        "runs_improved": int(improved),
        "wall_time_s": time.perf_counter() - start,
    }
    human = (f"{runs} runs x {episodes} episodes, {scenario}, reward {name}: mean baseline return "
             f"(eq. 8) {np.mean(first):.0f} over the first 10 episodes -> {np.mean(last):.0f} over the "
             f"last 10; {improved}/{runs} runs improved by >= 10%; results in {out}")
    emit(summary, as_json, human)
