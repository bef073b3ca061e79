"""Teach a task file with default settings, then RL from the taught policy: does it keep it?

For seeds 0..N-1: the `noisy` simulated teacher teaches the task (its defaults: the task file's
COACH settings, its green light, at most ``--budget`` episodes); the final policy is rolled out
alone (`soaprl.teaching.check_alone`); then PoWER runs from the taught policy under the env's
reward and under the session's SOAP reward (the default learned reward) with the task's default
exploration, ``--episodes`` episodes, evaluating the mean policy every ``--eval-every``. A run
*keeps* the policy when every evaluation's env return is at least the taught policy's own minus
10% of its magnitude (>= 90% of a positive score). Writes JSON (every run) and prints a table.

    python benchmarks/scale_tasks.py examples/double_pendulum/double_pendulum.toml \\
        --out benchmarks/results/scale_double_pendulum.json
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

import soaprl
from soaprl.objectives.ensemble import RESAMPLABLE


def kept(evals: list[float], taught: float) -> bool:
    """Every evaluation within 10% of the taught score's magnitude below it."""
    return min(evals) >= taught - 0.1 * abs(taught)


def main() -> None:
    """Teach, train, write the JSON, print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("task")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="seeds first-seed .. first-seed + seeds - 1 (the issue's measure is "
                        "0-4; others check a setting chosen on them)")
    parser.add_argument("--budget", type=int, default=60)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--eval-every", type=int, default=10)
    parser.add_argument("--learner", action="append", default=None,
                        help="learned rewards to train under besides the env's (repeatable; "
                        "default: soap, the session's own online SOAP reward; others are learned "
                        "from the session by soaprl.learn_reward)")
    parser.add_argument("--sigma", type=float, default=None,
                        help="a fixed PoWER sigma instead of the task's (its floor a tenth), to "
                        "compare with sigma = auto")
    parser.add_argument("--floor-at-start", choices=("on", "off"), default=None,
                        help="PoWER's floor_at_start on or off instead of the task's (its [search])")
    parser.add_argument("--success-rule", choices=("on", "off"), default=None,
                        help="PoWER's success_rule on or off instead of the task's (its [search])")
    parser.add_argument("--consensus", type=float, default=None,
                        help="PoWER's consensus instead of the task's (its [search]; 0: off)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    search = None if args.sigma is None else {"sigma": args.sigma, "sigma_min": args.sigma / 10}
    if args.floor_at_start is not None:
        search = {**(search or {}), "floor_at_start": args.floor_at_start == "on"}
    if args.consensus is not None:
        search = {**(search or {}), "consensus": args.consensus}
    if args.success_rule is not None:
        search = {**(search or {}), "success_rule": args.success_rule == "on"}
    learners = args.learner or ["soap"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            t0 = time.time()
            session = Path(tmp) / f"s{seed}.db"
            taught = soaprl.teach(args.task, teacher="noisy", seed=seed, session=session,
                                  max_episodes=args.budget)
            rewards: list[tuple[str, Path | None]] = [("env", None)]
            for name in learners:
                path = Path(tmp) / f"{name}{seed}.json"
                # A task that asks for consensus gets ensembles: teach's SOAP reward carries one,
                # the other comparison learners draw as many.
                members = (None if taught.reward.ensemble is None or name not in RESAMPLABLE
                           else len(taught.reward.ensemble))
                learned = taught.reward if name == "soap" else soaprl.learn_reward(
                    session, method=name, task=args.task, ensemble=members)
                learned.save(path)
                rewards.append((name, path))
            row = {"seed": seed, "episodes": len(taught.session.episodes),
                   "green_light": taught.session.config.get("approved_episode") is not None,
                   "alone": taught.alone.to_dict(), "teach_s": round(time.time() - t0, 1),
                   "rl": {}}
            for name, reward in rewards:
                t1 = time.time()
                result = soaprl.train(args.task, reward=reward, init_policy=session, runs=1,
                                      episodes=args.episodes, eval_every=args.eval_every, seed=seed,
                                      options=search)
                run = result.runs[0]
                evals = [float(v) for v in run.eval_env_returns]
                row["rl"][name] = {"evals": evals, "taught": evals[0],
                                   "kept": kept(evals, evals[0]),
                                   "final_no_worse": evals[-1] >= evals[0],
                                   "sigma": result.config.run_search_options["sigma"],
                                   "floor_at_start": bool(result.config.run_search_options.get(
                                       "floor_at_start", False)),
                                   "success_rule": bool(result.config.run_search_options.get(
                                       "success_rule", False)),
                                   "consensus": float(result.config.run_search_options.get(
                                       "consensus", 0.0)),
                                   "seconds": round(time.time() - t1, 1)}
            rows.append(row)
            print(json.dumps({k: row[k] for k in ("seed", "episodes", "green_light")}
                             | {"alone": row["alone"]["n_solved"],
                                "kept": {k: v["kept"] for k, v in row["rl"].items()},
                                "min_eval": {k: min(v["evals"]) for k, v in row["rl"].items()},
                                "taught": row["rl"]["env"]["taught"],
                                "final": {k: v["evals"][-1] for k, v in row["rl"].items()}}),
                  flush=True)
    green = [r for r in rows if r["green_light"]]
    summary = {
        "task": args.task, "seeds": args.seeds, "first_seed": args.first_seed, "sigma": args.sigma or "auto",
        "floor_at_start": args.floor_at_start or "the task's",
        "success_rule": args.success_rule or "the task's",
        "consensus": "the task's" if args.consensus is None else args.consensus,
        "budget": args.budget, "episodes": args.episodes,
        "green_lit": len(green), "episodes_to_green": [r["episodes"] for r in green],
        "alone_all_starts": sum(r["alone"]["all_solved"] for r in rows),
        "kept": {k: sum(r["rl"][k]["kept"] for r in green) for k in ("env", *learners)},
        "final_no_worse": {k: sum(r["rl"][k]["final_no_worse"] for r in green)
                           for k in ("env", *learners)},
        "mean_eval_last": {k: float(np.mean([r["rl"][k]["evals"][-1] for r in green] or [np.nan]))
                           for k in ("env", *learners)},
    }
    print(json.dumps(summary))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"summary": summary, "runs": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
