"""`soaprl train TASK`: learning curves of policy search under a learned or the env's reward."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from soaprl.cli import app, emit, err_console, interrupt

DEFAULT_OUT = Path("runs") / "results.db"


def load_init_theta(path: Path, task: Any) -> np.ndarray:
    """Policy reuse: flat weights from a session file (its taught policy) or a policy JSON."""
    from soaprl.api import policy_weights

    return policy_weights(path, task)


def build_config(
    task: str,
    reward: str,
    scenario: str | None,
    init_policy: Path | None,
    episodes: int,
    seed: int,
    method: str,
    eval_every: int,
    engine: str = "linear",
    sigma: str | None = None,
    floor_at_start: bool | None = None,
    success_rule: bool | None = None,
    consensus: float | None = None,
) -> Any:
    """Validate the options into a `TrainConfig` (one-line errors)."""
    from soaprl.api import train_config
    from soaprl.errors import SoaprlError

    options = sigma_options(sigma, method, engine)
    for flag, value in (("floor-at-start", floor_at_start), ("success-rule", success_rule)):
        if value is None:
            continue
        if engine != "linear" or method != "power":
            raise SoaprlError(f"--{flag} is a rule of PoWER's (--method power, the linear engine)")
        options[flag.replace("-", "_")] = bool(value)
    if consensus is not None:
        if engine != "linear" or method != "power":
            raise SoaprlError("--consensus is a rule of PoWER's (--method power, the linear engine)")
        options["consensus"] = float(consensus)  # its range: checked by the config (check_consensus)
    return train_config(task, reward=None if reward == "baseline" else Path(reward),
                        scenario=scenario, init_policy=init_policy, episodes=episodes, seed=seed,
                        method=method, eval_every=eval_every, engine=engine, options=options)


def sigma_options(sigma: str | None, method: str, engine: str) -> dict[str, Any]:
    """``--sigma auto|X`` as search options: sigma and its floor (X times the method's floor
    ratio, `soaprl.rl.training.AUTO_SIGMA_MIN`), or both ``"auto"``."""
    import math

    from soaprl.errors import SoaprlError
    from soaprl.rl.training import AUTO_SIGMA_MIN

    if sigma is None:
        return {}
    if engine != "linear":
        raise SoaprlError(f"--sigma is the linear engine's exploration; the {engine} engine has its own")
    if sigma == "auto":
        return {"sigma": "auto", "sigma_min": "auto"}
    try:
        value = float(sigma)
    except ValueError:
        raise SoaprlError(f"--sigma expects a positive number or 'auto', got {sigma!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise SoaprlError(f"--sigma expects a positive number or 'auto', got {sigma!r}")
    return {"sigma": value, "sigma_min": value * AUTO_SIGMA_MIN.get(method, 0.1)}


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
    engine: str = typer.Option(
        "linear", metavar="linear|sb3-sac|sb3-ppo",
        help="linear: policy search (--method) on the linear RBF policy; sb3-sac, sb3-ppo: a "
        "neural policy by stable-baselines3 (needs soaprl[sb3])."),
    eval_every: int = typer.Option(10, metavar="N", help="Evaluate the mean policy every N episodes."),
    sigma: str = typer.Option(
        None, metavar="auto|X",
        help="Initial exploration per weight of PoWER/CEM (its floor follows, a tenth for PoWER): "
        "a number, or auto (it moves the action by about 0.5; from a taught policy at most the "
        "taught weights' rms; docs/rl.md). Default: the task's (a task file's: auto; the "
        "built-in tasks' tuned values)."),
    floor_at_start: bool = typer.Option(
        None, "--floor-at-start/--no-floor-at-start",
        help="PoWER admits to its memory only rollouts at least as good as the first (from a "
        "taught policy: the taught policy's own rollout), so RL cannot average in explorations "
        "worse than the start (docs/rl.md). Default: the task's (a task file's [search] "
        "floor_at_start; off)."),
    success_rule: bool = typer.Option(
        None, "--success-rule/--no-success-rule",
        help="PoWER's exploration follows the 1/5 success rule: it shrinks while explorations "
        "do not enter the memory (from a taught policy that does the task: nearly all), never "
        "growing above the initial sigma (docs/rl.md). Default: the task's (a task file's "
        "[search] success_rule; off)."),
    consensus: float = typer.Option(
        None, "--consensus", metavar="Q",
        help="PoWER admits a rollout only when at least this share of the reward's ensemble "
        "members (learn-reward --ensemble) rank it no worse than the first (the taught "
        "policy's own rollout); 0: off (docs/rl.md). Default: the task's (a task file's "
        "[search] consensus; off)."),
    out: Path = typer.Option(DEFAULT_OUT, metavar="RESULTS.db",
                             help="Results file (SQLite); finished runs are skipped."),
    force: bool = typer.Option(False, "--force", help="Recompute runs stored by another engine version."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Run policy search on TASK under a reward; store both learning curves of every run."""
    from soaprl.cli.progress import ConsoleProgress
    from soaprl.executors import cap_workers
    from soaprl.experiments.jobs import train_runs
    from soaprl.limits import MAX_RUNS, check_int
    from soaprl.paths import check_output

    check_int(runs, "--runs", high=MAX_RUNS)
    # SQLite's journal has the longest name written beside the results file.
    check_output(out, "results file", inputs=(None if reward == "baseline" else reward, init_policy),
                 exist_ok=True, longest=f"{out.name}-journal")
    config = build_config(task, reward, scenario, init_policy, episodes, seed, method, eval_every,
                          engine, sigma, floor_at_start, success_rule, consensus)
    if reward != "baseline":
        from soaprl.objectives.early_end import early_end_warning
        from soaprl.objectives.reward import LinearReward

        warning = early_end_warning(LinearReward.load(reward))
        if warning:
            err_console.print(warning)
    capped = cap_workers(workers, runs)
    if workers is not None and capped < workers:
        err_console.print(f"note: {capped} worker processes (one per core, at most one per run), "
                          f"not {workers}")
    workers = capped
    start = time.perf_counter()
    progress = ConsoleProgress()
    interrupt.set_note(lambda: f"{progress.finished} runs finished now are kept in {out}; resume with "
                               "the same command (stored runs are skipped)")
    results, stats = train_runs(config, runs, workers=workers, out=out, progress=progress,
                                recompute=force)
    wall = time.perf_counter() - start
    # The paper averages the last 100 of 1000 episodes; shorter runs average their last quarter.
    last = max(1, min(100, episodes // 4))
    summary = {
        "task": config.task, "scenario": config.scenario, "reward": config.reward_name,
        "reward_file": None if reward == "baseline" else str(reward),
        "init_policy": None if init_policy is None else str(init_policy),
        "method": method, "engine": engine, "runs": runs, "episodes": episodes, "seed": seed,
        "workers": workers,
        "skipped": stats["skipped"], "out": str(out), "config_hash": config.config_hash(),
        "window": last, **summarize(config, results, last), "wall_time_s": wall,
        # The exploration the runs started with (after "auto" and the reuse factor).
        "sigma": config.run_search_options.get("sigma") if engine == "linear" else None,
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
