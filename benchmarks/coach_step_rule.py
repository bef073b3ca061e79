"""COACH's step rule: episodes to the simulated teacher's green light, plain vs normalized.

Under the plain step (theta += alpha h e f) a correction moves the action by alpha e (f . f),
which falls geometrically with the grid's dimensions; the normalized step
(theta += alpha h e f / (f . f)) moves it by alpha e on any features. This script teaches a task
with each (rule, e) over seeds and writes, per setting, the episodes to the green light (budget
+ 1 when it never came), the share of seeds green-lit and the share whose final policy does the
task alone (the task's success test on one teacher-free rollout from the task's start).

    python benchmarks/coach_step_rule.py cartpole --seeds 5 --out docs/results/coach_step_rule.json
    python benchmarks/coach_step_rule.py examples/double_pendulum/double_pendulum.toml ...
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from soaprl.coach import CoachConfig
from soaprl.task import get_task, register_task
from soaprl.teaching import TeachConfig, run_episode, teach

SETTINGS = (("plain", 5.0), ("normalized", 0.1), ("normalized", 0.2), ("normalized", 0.5),
            ("normalized", 1.0))


def one(task: str, rule: str, e: float, seed: int, budget: int, tmp: Path) -> dict:
    """Teach once; episodes, green light, and the final policy's teacher-free rollout."""
    spec = get_task(task)
    if rule == "d-coach":  # the neural policy (soaprl.neural), e in action units
        cfg = TeachConfig(task=task, teacher="noisy", seed=seed, max_episodes=budget,
                          policy="mlp", neural={"error_magnitude": e})
    else:
        cfg = TeachConfig(task=task, teacher="noisy", seed=seed, max_episodes=budget,
                          coach=CoachConfig.for_task(spec.coach, step_rule=rule, error_magnitude=e))
    r = teach(cfg, tmp / f"{rule}-{e}-{seed}.db")
    env = spec.make_env(**spec.default_env_options)
    alone = run_episode(env, r.policy.copy(), None, None, 0)
    approved = r.session.config.get("approved_episode") is not None
    return {"rule": rule, "e": e, "seed": seed, "episodes": len(r.session.episodes),
            "green_light": approved, "alone_solved": bool(spec.solved(alone)),
            "alone_steps": alone.length, "stalled": bool(r.warnings)}


def main() -> None:
    """Run the settings over seeds; print one line per setting; write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("task")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--budget", type=int, default=60)
    parser.add_argument("--setting", action="append", default=None,
                        help="RULE:E (repeatable; default: the built-in list); RULE d-coach: "
                        "the neural policy taught by D-COACH")
    parser.add_argument("--alone", action="store_true",
                        help="the green light also needs the policy to do the task alone "
                        "(green_light_alone; for a registered task such as the cart-pole)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.alone:
        task = get_task(args.task)
        if not task.green_light_alone:
            name = f"{task.name}-alone"
            register_task(name, lambda: dataclasses.replace(task, name=name, green_light_alone=True),
                          replace=True)
            args.task = name
    settings = SETTINGS if not args.setting else [
        (s.split(":")[0], float(s.split(":")[1])) for s in args.setting]
    rows, summary = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for rule, e in settings:
            t0 = time.time()
            runs = [one(args.task, rule, e, s, args.budget, Path(tmp)) for s in range(args.seeds)]
            rows += runs
            eps = [r["episodes"] if r["green_light"] else args.budget + 1 for r in runs]
            line = {"rule": rule, "e": e, "median_episodes": float(np.median(eps)),
                    "episodes": eps, "green_lit": sum(r["green_light"] for r in runs),
                    "alone_solved": sum(r["alone_solved"] for r in runs),
                    "stalled": sum(r["stalled"] for r in runs), "seeds": args.seeds,
                    "seconds": round(time.time() - t0, 1)}
            summary.append(line)
            print(json.dumps(line), flush=True)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"task": args.task, "budget": args.budget,
                                        "green_light_alone": get_task(args.task).green_light_alone,
                                        "teacher": "noisy", "summary": summary, "runs": rows},
                                       indent=1) + "\n")


if __name__ == "__main__":
    main()
