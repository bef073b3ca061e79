"""The examples' closing-note numbers: teaching episodes per seed, then RL under each reward.

For each example task file (Pendulum-v1 swing-up from hanging, MountainCarContinuous-v0):

1. the ``noisy`` simulated teacher teaches seeds 0..S-1 (up to ``--max-episodes``); the
   episodes it needs to give the green light are counted;
2. SOAP (online, from the session), REIRL, REIRLp and Bradley-Terry rewards are learned from
   each session (a task file's defaults: the absorbing end, SOAP's bounded step, the green light);
3. RL (PoWER with soaprl's default settings; from the taught policy its first episode is the
   policy itself, unperturbed) runs for R runs x E episodes under SOAP, REIRL, REIRLp,
   Bradley-Terry and the env's own reward, from scratch and from the taught policy; run i uses
   teacher seed i's rewards and policy. Reported: the env's return of the mean policy (no exploration) after
   the last episode, mean +- std over the runs.

Runs go through ``soaprl.rl.training.run_training`` on a process pool
(``soaprl.executors.LocalExecutor``): workers get the task file's path in the config and
load it themselves. Results are appended to ``--out`` (JSON lines) as they finish, and a
re-run skips what the file already holds; the summary is printed at the end.

    python benchmarks/gym_task_measurements.py [--seeds 10] [--runs 10] [--episodes 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TASKS = {
    "pendulum": REPO / "examples" / "pendulum" / "pendulum.toml",
    "mountain-car": REPO / "examples" / "mountain_car" / "mountain_car.toml",
}
REWARDS = ("soap", "reirl", "reirlp", "bt", "env")


def teach_seeds(task_file: Path, seeds: int, max_episodes: int, out: Path) -> list[dict[str, Any]]:
    """Teach every seed; the session's counts, its rewards' bodies and the taught policy."""
    from soaprl.objectives.learners import get_learner
    from soaprl.task import get_task
    from soaprl.teaching import TeachConfig, teach

    task = get_task(task_file)
    spec = task.reward_features()
    taught = []
    for seed in range(seeds):
        t0 = time.perf_counter()
        result = teach(TeachConfig(task=str(task_file), teacher="noisy", seed=seed,
                                   max_episodes=max_episodes), out / f"{task.name}-{seed}.db")
        eps = result.session.episodes
        rewards = {"soap": result.reward.to_dict()}
        for method in ("reirl", "reirlp", "bt"):
            rewards[method] = get_learner(method).learn([result.session], spec).to_dict()
        taught.append({
            "seed": seed, "episodes": len(eps), "solved": bool(result.solved),
            "returns": [round(e.baseline_return, 2) for e in eps],
            "corrections": int(sum(e.n_corrections for e in eps)),
            "seconds": round(time.perf_counter() - t0, 2),
            "rewards": rewards, "policy": result.policy.theta.ravel().tolist(),
        })
        print(f"  {task.name} seed {seed}: {len(eps)} episodes, "
              f"{'solved' if result.solved else 'NOT solved'}, last return {eps[-1].baseline_return:.1f}",
              flush=True)
    return taught


def run_one(payload: dict[str, Any]) -> dict[str, Any]:
    """One RL run (a top-level function: it runs in a worker process)."""
    from soaprl.rl.training import TrainConfig, run_training

    config = TrainConfig(
        task=payload["task"], reward=payload["reward"], reward_name=payload["reward_name"],
        init_theta=None if payload["theta"] is None else tuple(payload["theta"]),
        episodes=payload["episodes"], eval_every=payload["eval_every"], seed=payload["seed"],
        # From the taught policy, the first episode rolls it out unperturbed, so worse samples
        # cannot pull the search's mean away from it (soaprl.rl.loop).
        roll_out_start=payload["theta"] is not None,
    )
    result = run_training(config, payload["run"])
    return {
        "task": payload["name"], "reward": payload["reward_name"], "start": payload["start"],
        "run": payload["run"], "episodes": payload["episodes"],
        "final_env_return": float(result.eval_env_returns[-1]),
        "start_env_return": float(result.eval_env_returns[0]),
        "eval_env_returns": [float(v) for v in result.eval_env_returns],
        "restarts": int(result.restarts), "seconds": round(float(result.wall_time), 2),
    }


def main() -> None:
    """Teach, learn, train; print the tables."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--eval-every", type=int, default=100)
    parser.add_argument("--max-episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "gym_task_measurements.jsonl")
    args = parser.parse_args()
    from soaprl.executors import LocalExecutor

    args.out.parent.mkdir(parents=True, exist_ok=True)
    done: list[dict[str, Any]] = []
    if args.out.exists():
        done = [json.loads(line) for line in args.out.read_text().splitlines() if line.strip()]
    have = {(d["task"], d["reward"], d["start"], d["run"], d["episodes"]) for d in done if "run" in d}
    teaching: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.tasks.split(","):
            print(f"teaching {name} ({args.seeds} seeds, noisy teacher)", flush=True)
            teaching[name] = teach_seeds(TASKS[name], args.seeds, args.max_episodes, Path(tmp))
    payloads = []
    for name, taught in teaching.items():
        for run in range(min(args.runs, len(taught))):
            seed_data = taught[run]
            for reward_name in REWARDS:
                for start in ("scratch", "reuse"):
                    key = (name, reward_name, start, run, args.episodes)
                    if key in have:
                        continue
                    payloads.append({
                        "name": name, "task": str(TASKS[name]), "run": run, "seed": 0,
                        "reward": None if reward_name == "env" else seed_data["rewards"][reward_name],
                        "reward_name": reward_name, "start": start,
                        "theta": seed_data["policy"] if start == "reuse" else None,
                        "episodes": args.episodes, "eval_every": args.eval_every,
                    })
    print(f"{len(payloads)} RL runs to do ({len(have)} already in {args.out})", flush=True)
    t0 = time.perf_counter()
    with args.out.open("a") as sink:
        executor = LocalExecutor(args.workers)
        try:
            for i, (_, row) in enumerate(executor.run(run_one, payloads), start=1):
                sink.write(json.dumps(row) + "\n")
                sink.flush()
                done.append(row)
                print(f"  [{i}/{len(payloads)} {time.perf_counter() - t0:6.0f} s] {row['task']} "
                      f"{row['reward']:6s} {row['start']:7s} run {row['run']}: final env return "
                      f"{row['final_env_return']:8.1f} ({row['seconds']} s)", flush=True)
        finally:
            executor.close()
    report(teaching, done, args.episodes)


def report(teaching: dict[str, list[dict[str, Any]]], rows: list[dict[str, Any]], episodes: int) -> None:
    """Print the teaching counts and the RL table (markdown)."""
    for name, taught in teaching.items():
        counts = [t["episodes"] if t["solved"] else None for t in taught]
        within = sum(1 for c in counts if c is not None and c <= 40)
        shown = " ".join("-" if c is None else str(c) for c in counts)
        print(f"\n{name}: episodes to the green light per seed: {shown}; "
              f"within 40 in {within}/{len(counts)}")
    print("\n| task | reward | from scratch | taught policy reused |\n|---|---|---|---|")
    for name in teaching:
        for reward_name in REWARDS:
            cells = []
            for start in ("scratch", "reuse"):
                vals = np.array([r["final_env_return"] for r in rows if r["task"] == name
                                 and r["reward"] == reward_name and r["start"] == start
                                 and r["episodes"] == episodes])
                cells.append(f"{vals.mean():.1f} +- {vals.std():.1f} (n={vals.size})" if vals.size else "-")
            print(f"| {name} | {reward_name} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
