"""Does judging ties on the step cap close the executed-curve plateau? A small side-by-side run.

    python scripts/plateau_fix.py TEACHING_DIR [--scenario S] [--runs N] [--episodes E]

Per reward (baseline, and the dir's SOAP and REIRL rewards), PoWER from scratch with the plain
memory rule and with ``cap_ties`` (:class:`soaprl.rl.search.PowerConfig`), the per-run Python
path: the executed rollouts' mean steps over the last 100 episodes and the mean policy's,
mean +- std over runs, and whether the baseline's numbers are unchanged (they must be).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from soaprl.objectives.reward import LinearReward
from soaprl.rl.training import TrainConfig, run_training


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path)
    ap.add_argument("--scenario", default="cart-position")
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--episodes", type=int, default=600)
    args = ap.parse_args(argv)
    rewards = {"baseline": None}
    for name in ("soap", "reirl"):
        path = args.dir / f"reward-{name}.json"
        if path.is_file():
            rewards[name] = LinearReward.load(path).to_dict()
    print(f"scenario {args.scenario}, {args.runs} runs x {args.episodes} episodes, PoWER from scratch")
    print("| reward | ties | executed, last 100 | evaluated, last 100 | "
          "runs' mean policy at 5000 at the end |")
    print("|---|---|---|---|---|")
    baseline_steps = {}
    for name, reward in rewards.items():
        for cap_ties in (False, True):
            cfg = TrainConfig(task="cartpole", scenario=args.scenario, reward=reward, reward_name=name,
                              method="power", episodes=args.episodes, eval_every=10, seed=0,
                              search={"cap_ties": cap_ties})
            runs = [run_training(cfg, j) for j in range(args.runs)]
            ex = np.array([r.steps[-100:].mean() for r in runs])
            ev = np.array([np.asarray(r.eval_steps)[-11:].mean() for r in runs])
            solved = sum(int(r.eval_steps[-1] >= 5000) for r in runs)
            if name == "baseline":
                baseline_steps[cap_ties] = np.concatenate([r.steps for r in runs])
            print(f"| {name} | {'step cap' if cap_ties else 'exact'} | {ex.mean():.0f} +- {ex.std():.0f} | "
                  f"{ev.mean():.0f} +- {ev.std():.0f} | {solved}/{args.runs} |", flush=True)
    same = np.array_equal(baseline_steps[False], baseline_steps[True])
    print(f"\nbaseline identical under both rules: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
