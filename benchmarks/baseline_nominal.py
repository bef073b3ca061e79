"""The acceptance run: baseline reward on `nominal`, from scratch, 50 runs x 1000 episodes.

    OMP_NUM_THREADS=1 nice python benchmarks/baseline_nominal.py [--workers K] [--out RESULTS.db]

Requires (issue 11) the mean steps balanced over episodes 901-1000 (the executed exploration
rollouts, all runs) to be at least 4500, and the mean policy, evaluated without exploration
after the last episode, to balance 5000 steps in at least 48 of the 50 runs. Both need PoWER's
memory to admit rollouts tied with its worst kept one: under this capped reward a
strictly-better rule froze the mean once ten rollouts reached 5000 (3834 +- 503 before the
fix). Prints those numbers, the evaluated curve's mean over the same window and the wall
time; exits 1 if a requirement fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from soaprl.experiments.jobs import train_runs
from soaprl.rl.training import TrainConfig

REQUIRED_MEAN = 4500.0
REQUIRED_SOLVED = 48


def main() -> int:
    """Run the 50 runs, print the numbers, exit 1 if a requirement fails."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--method", default="power")
    parser.add_argument("--out", default=None, help="also store the curves in this results file")
    args = parser.parse_args()
    config = TrainConfig(episodes=args.episodes, seed=args.seed, method=args.method, max_steps=5000)
    start = time.perf_counter()
    results, _ = train_runs(config, args.runs, workers=args.workers, out=args.out)
    wall = time.perf_counter() - start
    steps = np.stack([r.steps for r in results])
    last = steps[:, -100:]
    solved = sum(int(r.eval_steps[-1] >= config.max_steps) for r in results)
    first_solved = [
        int(r.eval_episodes[np.argmax(r.eval_steps >= config.max_steps)])
        for r in results if np.any(r.eval_steps >= config.max_steps)
    ]
    total_steps = int(steps.sum() + sum(r.eval_steps.sum() for r in results))
    print(f"{args.runs} runs x {args.episodes} episodes, baseline reward, nominal, from scratch, "
          f"{args.method}, {args.workers} workers")
    print(f"mean steps balanced, episodes {args.episodes - 99}-{args.episodes}: "
          f"{last.mean():.0f} (std over runs {last.mean(axis=1).std():.0f}; "
          f"required >= {REQUIRED_MEAN:.0f})")
    late = np.stack([r.eval_steps[r.eval_episodes >= args.episodes - 100] for r in results])
    print(f"evaluated mean policy, evaluations at episodes {args.episodes - 100}-{args.episodes}: "
          f"{late.mean():.0f} (std over runs {late.mean(axis=1).std():.0f})")
    print(f"final mean policy balances {config.max_steps} steps: {solved}/{args.runs} runs "
          f"(required >= {REQUIRED_SOLVED})")
    if first_solved:
        print(f"episodes until the mean policy first balanced {config.max_steps} steps: median "
              f"{np.median(first_solved):.0f}, 90th percentile {np.percentile(first_solved, 90):.0f}")
    print(f"restarts: {sum(r.restarts for r in results)} over {args.runs} runs")
    print(f"mean per 100 episodes: {[int(steps[:, i:i + 100].mean()) for i in range(0, args.episodes, 100)]}")
    print(f"wall time: {wall:.1f} s for {total_steps:,} simulated steps "
          f"({total_steps / wall:,.0f} steps/s over all workers)")
    if (args.runs, args.episodes) != (50, 1000):
        print("(requirements are checked at 50 runs x 1000 episodes only)")
        return 0
    return 0 if last.mean() >= REQUIRED_MEAN and solved >= REQUIRED_SOLVED else 1


if __name__ == "__main__":
    sys.exit(main())
