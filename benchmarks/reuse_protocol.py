"""The reuse protocol, measured: RL from a taught policy keeps what the taught policy does.

    OMP_NUM_THREADS=1 python benchmarks/reuse_protocol.py [--seeds 5] [--runs 10] [--part curve,keep]

Teaching (cached in ``--out``/results.db, one job per task and seed): the cart-pole as its
Fig. 4a-teach-start study teaches it (the ``noisy`` teacher, the paper's two chained runs,
40 + 60 episodes at most); the examples (``examples/pendulum``, ``examples/mountain_car``) with
the ``noisy`` teacher, 100 episodes at most. The rewards are the teaching stage's own (SOAP
online, REIRL, REIRLp) and the env's (``baseline``). Run j uses teacher seed j mod seeds.

``curve``: the cart-pole's heavy-pole-teach-start reuse curve under the env's reward (the mean
policy evaluated without exploration every 5 episodes), for the protocol's settings side by
side: the old runs (no roll-out of the start, scratch exploration), the taught policy rolled
out first with exploration x1, x0.5, x0.3, x0.1 of scratch.

``transfer``: the same settings on the cart-pole's heavy-pole and cart-position scenarios,
where the taught policy falls within tens of steps: what less exploration costs when the
taught policy has to be relearned (300 episodes, evaluated every 10).

``example``: the same on the examples' transfer scenarios (the pendulum's push and heavy
gravity, the mountain car's left start), 100 episodes, evaluated every 10 (env return).

``--variants x0.3,x0.3f --keep-variants x0.3,x0.3f`` compares the default with PoWER's floor at
the start (``floor_at_start``: the memory admits only rollouts at least as good as the taught
policy's own).

``keep``: on every task's teaching env (the scenario ``nominal``), the mean policy after 30
episodes against the taught policy's own score (the evaluation at episode 0), under each
reward, for the old runs and the protocol's default. A run keeps it when its score after 30
episodes is at least the taught score minus 10% of its magnitude (for the positive scores of
the cart-pole and mountain car: >= 90% of it; Pendulum's returns are negative).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TASKS = {
    "cartpole": "cartpole",
    "pendulum": str(REPO / "examples" / "pendulum" / "pendulum.toml"),
    "mountain-car": str(REPO / "examples" / "mountain_car" / "mountain_car.toml"),
}
REWARDS = ("baseline", "soap", "reirl", "reirlp")
#: Cart-pole scenarios where the taught policy falls within tens of steps (docs/rl.md): what
#: less exploration costs a reuse run that must learn anew.
TRANSFER = ("heavy-pole", "cart-position")
#: The examples' transfer scenarios (task, scenario), for the ``example`` part.
EXAMPLE_TRANSFER = (("pendulum", "push"), ("pendulum", "heavy-gravity"), ("mountain-car", "left-start"))
#: The settings compared: label -> (roll_out_start, reuse_exploration, floor_at_start). ``old``:
#: no roll-out of the start, scratch exploration (the runs before the protocol); ``xS``: the
#: taught policy rolled out first, exploration S x scratch; ``x0.3f``: the default with PoWER's
#: floor at the start (`soaprl.rl.search.PowerConfig.floor_at_start`).
VARIANTS = {
    "old": (False, 1.0, False),
    "x1": (True, 1.0, False),
    "x0.5": (True, 0.5, False),
    "x0.3": (True, 0.3, False),
    "x0.1": (True, 0.1, False),
    "x0.3f": (True, 0.3, True),
}


def teaching_job(task: str, seed: int, out: Path) -> dict[str, Any]:
    """The teaching job of one task and seed (the cart-pole's: its Fig. 4a-teach-start stage)."""
    from soaprl.experiments.config import load_config
    from soaprl.experiments.jobs import teaching_payload
    from soaprl.experiments.sweep import teaching_jobs
    from soaprl.store.results import job_key

    if task == "cartpole":
        from soaprl.task import get_task

        cfg = load_config(get_task("cartpole").configs / "cartpole-fig4a-teach-start.toml")
        cfg = replace(cfg, teaching=replace(cfg.teaching, seeds=(seed,)))
        return teaching_jobs(cfg, out)[seed]
    payload = teaching_payload(TASKS[task], "noisy", [{"seed": seed, "max_episodes": 100, "env_options": {}}])
    key = job_key(payload)
    folder = out / "teaching" / f"{task}-{seed}-{key[:10]}"
    return {"key": key, "payload": payload, "files": {"out": str(folder)}}


def taught(store: Any, job: dict[str, Any]) -> tuple[tuple[float, ...], dict[str, Any]]:
    """The taught policy's flat weights and the stage's reward bodies by name."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.store.sessions import read_session

    row = store.get(job["key"])
    tdir = Path(job["files"]["out"])
    theta = read_session(tdir / row["policy_session"], with_steps=False).policy_theta.reshape(-1)
    rewards = {name: LinearReward.load(tdir / f).to_dict() for name, f in row["rewards"].items()}
    return tuple(float(v) for v in theta), rewards


def pays_for_it(job: dict[str, Any]) -> bool:
    """Whether a run's reward pays for the taught behaviour: the taught policy's return under it
    exceeds the zero policy's (which does nothing: the cart-pole falls, the pendulum hangs, the
    car stays in the valley). A constant reward (all-zero weights) pays for nothing."""
    from soaprl.rl.training import TrainConfig, make_rollout

    config = TrainConfig.from_dict(job["payload"]["config"])
    rollout = make_rollout(config)
    theta = np.asarray(config.init_theta, dtype=np.float64)
    return bool(rollout.run(theta).ret > rollout.run(np.zeros_like(theta)).ret)


def main() -> None:
    """Teach (or read back), run the RL jobs, print the tables."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--runs", type=int, default=10, help="RL runs per curve")
    parser.add_argument("--curve-episodes", type=int, default=100)
    parser.add_argument("--transfer-episodes", type=int, default=300)
    parser.add_argument("--part", default="curve,transfer,example,keep")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--keep-variants", default="old,x1,x0.3")
    parser.add_argument("--variants", default="old,x1,x0.5,x0.3,x0.1",
                        help="the settings of the curve, transfer and example parts")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "reuse_protocol")
    args = parser.parse_args()
    from soaprl.executors import LocalExecutor
    from soaprl.experiments.jobs import train_payload
    from soaprl.experiments.runner import JobRunner
    from soaprl.rl.training import TrainConfig
    from soaprl.store.results import ResultsStore, job_key

    parts = set(args.part.split(","))
    tasks = args.tasks.split(",") if parts & {"keep", "example"} else ["cartpole"]
    executor = LocalExecutor(args.workers)
    t0 = time.perf_counter()
    with ResultsStore(args.out / "results.db") as store:
        runner = JobRunner(store, executor)
        teach = {(t, s): teaching_job(t, s, args.out) for t in tasks for s in range(args.seeds)}
        runner.run(list(teach.values()), "teaching")
        print(f"teaching done ({time.perf_counter() - t0:.0f} s)", flush=True)
        stages = {k: taught(store, j) for k, j in teach.items()}
        jobs: dict[tuple, dict[str, Any]] = {}

        def add(tag: tuple, task: str, scenario: str, reward: str, episodes: int, every: int,
                variant: str) -> None:
            ros, scale, floor = VARIANTS[variant]
            for j in range(args.runs):
                theta, rewards = stages[(task, j % args.seeds)]
                config = TrainConfig(task=TASKS[task], scenario=scenario, reward=rewards.get(reward),
                                     reward_name=reward, init_theta=theta, episodes=episodes,
                                     eval_every=every, roll_out_start=ros, reuse_exploration=scale,
                                     search={"floor_at_start": True} if floor else {})
                payload = train_payload(config, j)
                jobs[(*tag, j)] = {"key": job_key(payload), "payload": payload, "files": {}}

        variants = args.variants.split(",")
        if "curve" in parts:
            for v in variants:
                add(("curve", v), "cartpole", "heavy-pole-teach-start", "baseline", args.curve_episodes, 5, v)
        if "transfer" in parts:
            for scen in TRANSFER:
                for v in variants:
                    add(("transfer", scen, v), "cartpole", scen, "baseline", args.transfer_episodes, 10, v)
        if "example" in parts:
            for task, scen in EXAMPLE_TRANSFER:
                for v in variants:
                    add(("example", task, scen, v), task, scen, "baseline", 100, 10, v)
        keep_variants = args.keep_variants.split(",")
        if "keep" in parts:
            for task in tasks:
                for reward in REWARDS:
                    for v in keep_variants:
                        add(("keep", task, reward, v), task, "nominal", reward, 30, 30, v)
        runner.run(list(jobs.values()), "RL runs")
        print(f"RL done ({time.perf_counter() - t0:.0f} s)\n", flush=True)
        rows = {k: store.get(j["key"]) for k, j in jobs.items()}
    executor.close()
    if "curve" in parts:
        at = [0, 5, 10, 20, 30, 50, args.curve_episodes]
        print("cart-pole heavy-pole-teach-start, reuse, env reward: evaluated mean policy (steps), "
              f"mean over {args.runs} runs\n")
        print("| setting | " + " | ".join(f"ep {e}" for e in at) + " |")
        print("|---|" + "---|" * len(at))
        for v in variants:
            ev = np.array([rows[("curve", v, j)]["eval_steps"] for j in range(args.runs)], dtype=float)
            idx = [list(rows[("curve", v, 0)]["eval_episodes"]).index(e) for e in at]
            print(f"| {v} | " + " | ".join(f"{ev[:, i].mean():.0f}" for i in idx) + " |")
    if "transfer" in parts:
        at = [0, 10, 30, 100, 200, args.transfer_episodes]
        print("\ncart-pole transfer scenarios where the taught policy falls early, reuse, env reward: "
              f"evaluated mean policy (steps), mean over {args.runs} runs\n")
        print("| scenario | setting | " + " | ".join(f"ep {e}" for e in at) + " |")
        print("|---|---|" + "---|" * len(at))
        for scen in TRANSFER:
            for v in variants:
                ev = np.array([rows[("transfer", scen, v, j)]["eval_steps"] for j in range(args.runs)],
                              dtype=float)
                idx = [list(rows[("transfer", scen, v, 0)]["eval_episodes"]).index(e) for e in at]
                print(f"| {scen} | {v} | " + " | ".join(f"{ev[:, i].mean():.0f}" for i in idx) + " |")
    if "example" in parts:
        at = [0, 10, 30, 100]
        print("\nthe examples' transfer scenarios, reuse, env reward: evaluated mean policy (env return), "
              f"mean over {args.runs} runs\n")
        print("| task | scenario | setting | " + " | ".join(f"ep {e}" for e in at) + " |")
        print("|---|---|---|" + "---|" * len(at))
        for task, scen in EXAMPLE_TRANSFER:
            for v in variants:
                ev = np.array([rows[("example", task, scen, v, j)]["eval_env_returns"]
                               for j in range(args.runs)], dtype=float)
                idx = [list(rows[("example", task, scen, v, 0)]["eval_episodes"]).index(e) for e in at]
                cells = " | ".join(f"{ev[:, i].mean():.0f}" for i in idx)
                print(f"| {task} | {scen} | {v} | {cells} |")
    if "keep" in parts:
        print("\nteaching env, reuse, 30 episodes: runs whose mean policy keeps >= 90% of the taught "
              "score / runs whose reward pays for the taught behaviour (score: env return; mean score "
              "taught -> after 30 over all runs)\n")
        print("| task | reward | " + " | ".join(keep_variants) + " |")
        print("|---|---|" + "---|" * len(keep_variants))
        paying = {(task, reward, j): pays_for_it(jobs[("keep", task, reward, keep_variants[0], j)])
                  for task in tasks for reward in REWARDS for j in range(args.runs)}
        for task in tasks:
            for reward in REWARDS:
                cells = []
                for v in keep_variants:
                    ev = np.array([rows[("keep", task, reward, v, j)]["eval_env_returns"]
                                   for j in range(args.runs)], dtype=float)
                    start, end = ev[:, 0], ev[:, -1]
                    kept = end >= start - 0.1 * np.abs(start)
                    pays = np.array([paying[(task, reward, j)] for j in range(args.runs)])
                    cell = (f"{int((kept & pays).sum())}/{int(pays.sum())} "
                            f"({start.mean():.0f} -> {end.mean():.0f})")
                    if (~pays).any():
                        cell += f"; {int((~pays).sum())} not paying: {int((kept & ~pays).sum())} kept"
                    cells.append(cell)
                print(f"| {task} | {reward} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
