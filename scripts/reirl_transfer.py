"""The best REIRL eps on transfer (an upper bound: it is chosen on the outcome it is judged by).

    python scripts/reirl_transfer.py TEACHING_DIR [TEACHING_DIR ...] --task-config NAME [--runs N]

For every eps scale of :data:`soaprl.objectives.reirl.EPS_SCALES`, learns REIRL and REIRLp from
each teacher seed's sessions (the dirs' run*.db) and trains the study's RL on them (the first
curve's scenario, its RL settings; run j on teacher seed j mod n, RL run index j as the study
does), beside the baseline reward and the dirs' SOAP rewards. Prints each reward's final env
return: the executed rollouts' mean over the final window and the mean policy's, mean +- std over
runs. Meant for the visual servo (1-2 s per run); a cart-pole run is ~100x longer.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.executors import LocalExecutor
from soaprl.experiments.config import builtin_config
from soaprl.objectives.reirl import EPS_SCALES, ReirlConfig, ReirlLearner, ReirlpLearner
from soaprl.objectives.reward import LinearReward
from soaprl.rl.training import TrainConfig, run_training
from soaprl.store.sessions import read_session
from soaprl.task import get_task


def _train(pair: tuple[TrainConfig, int]):  # noqa: ANN202
    return run_training(*pair)


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--task-config", required=True, help="a built-in study config, e.g. visual-servo-paper")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--workers", type=int, default=None, help="processes (default: the CPUs)")
    args = ap.parse_args(argv)
    try:
        cfg = builtin_config(args.task_config, args.task_config.split("-paper")[0].split("-fig")[0])
        sessions = [[read_session(r) for r in sorted(d.glob("run*.db"))] for d in args.dirs]
        soap = [LinearReward.load(d / "reward-soap.json") for d in args.dirs]
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    task = get_task(cfg.task)
    spec = task.reward_features()
    curve = cfg.curves[0]
    window = min(10, max(1, cfg.rl.episodes // 10))

    def configs(rewards: list[LinearReward | None], name: str) -> list[tuple[TrainConfig, int]]:
        out = []
        for j in range(args.runs):
            r = rewards[j % len(rewards)]
            body = None if r is None else r.to_dict()
            out.append((TrainConfig(task=cfg.task, scenario=curve.scenario, reward=body, reward_name=name,
                                    method=cfg.rl.method, search=dict(cfg.rl.search),
                                    episodes=cfg.rl.episodes, eval_every=cfg.rl.eval_every,
                                    seed=cfg.rl.seed, rollout_options=dict(cfg.rl.rollout_options)), j))
        return out

    # Every reward's runs first, then all of them at once on the local pool (run j of a config
    # gives the same numbers on any worker).
    planned = [("baseline", "-", configs([None], "baseline")), ("soap", "-", configs(soap, "soap"))]
    for name, cls in (("reirl", ReirlLearner), ("reirlp", ReirlpLearner)):
        for k in EPS_SCALES:
            learner = cls(replace(ReirlConfig(), eps_scale=k))
            rewards = [learner.learn(s, spec) for s in sessions]
            zero = sum(not np.any(r.w) for r in rewards)
            planned.append((name, f"{k:g} ({zero} zero)", configs(rewards, name)))
    jobs = [pair for _, _, pairs in planned for pair in pairs]
    results: list = [None] * len(jobs)
    executor = LocalExecutor(args.workers)
    try:
        for done, (i, res) in enumerate(executor.run(_train, jobs), 1):
            results[i] = res
            if done % 20 == 0 or done == len(jobs):
                print(f"  RL runs: {done}/{len(jobs)}", file=sys.stderr, flush=True)
    finally:
        executor.close()
    rows, at = [], 0
    for name, k, pairs in planned:
        mine = results[at:at + len(pairs)]
        at += len(pairs)
        ex = np.array([np.mean(out.env_returns[-window:]) for out in mine])
        ev = np.array([np.mean(np.asarray(out.eval_env_returns)[-2:]) for out in mine])
        rows.append((name, k, ex, ev))
    print(f"{cfg.task}, scenario {curve.scenario}, {args.runs} runs x {cfg.rl.episodes} episodes; "
          f"env return over the last {window} executed episodes / the mean policy's last 2 evaluations")
    print("| reward | eps scale (seeds with w = 0) | executed | evaluated |")
    print("|---|---|---|---|")
    for name, k, ex, ev in rows:
        print(f"| {name} | {k} | {ex.mean():.0f} +- {ex.std():.0f} | {ev.mean():.0f} +- {ev.std():.0f} |")
    for name in ("reirl", "reirlp"):
        mine = [r for r in rows if r[0] == name]
        best = max(mine, key=lambda r: r[2].mean())
        print(f"\n{name}: best eps on transfer (executed; an UPPER BOUND, chosen on the outcome): "
              f"x {best[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
