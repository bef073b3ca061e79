"""The acceptance run: baseline reward on `nominal`, from scratch, 50 runs x 1000 episodes.

    OMP_NUM_THREADS=1 nice python benchmarks/baseline_nominal.py [--workers K] [--out RESULTS.db]

Requires the mean steps balanced over episodes 901-1000 (exploration rollouts, all runs) to be
at least 2500, and the mean policy, evaluated without exploration after the last episode, to
balance 5000 steps in at least 45 of the 50 runs. Prints those numbers and the wall time;
exits 1 if a requirement fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from soaprl.rl.training import TrainConfig, train

REQUIRED_MEAN = 2500.0
REQUIRED_SOLVED = 45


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
    config = TrainConfig(episodes=args.episodes, seed=args.seed, method=args.method)
    start = time.perf_counter()
    results = sorted(train(config, range(args.runs), workers=args.workers),
                     key=lambda r: r.run_index)
    wall = time.perf_counter() - start
    if args.out:
        from soaprl.results import ResultsStore

        with ResultsStore(args.out) as store:
            for r in results:
                store.write_run(config, r)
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
