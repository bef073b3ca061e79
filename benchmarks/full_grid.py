"""Wall time of the paper-scale cart-pole grid: all five figures, teaching stage included.

    python benchmarks/full_grid.py                 # the whole grid (50 runs x 1000 episodes per curve)
    python benchmarks/full_grid.py --fraction 0.2  # 10 runs per curve, time scaled up by 5

Every curve's runs are independent, so the grid's cost is proportional to its number of runs;
``--fraction`` runs that share of each curve's runs and reports the measured time and the
projection to the whole grid. The goal is 5 minutes, the limit 15, on this 2-core machine.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from soaprl.cli.reproduce import reproduce_configs
from soaprl.executors import LocalExecutor
from soaprl.experiments.sweep import run_sweep


def main() -> None:
    """Run the grid (or a fraction of it) and print the times."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--fraction", type=float, default=1.0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None, help="keep the results here")
    args = parser.parse_args()
    configs = reproduce_configs("cartpole", False, [], [])
    runs = max(1, round(configs[0].rl.runs * args.fraction))
    configs = [replace(c, rl=replace(c.rl, runs=runs)) for c in configs]
    n_runs = sum(len(c.curves) * c.rl.runs for c in configs)
    executor = LocalExecutor(args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        run_sweep(configs, out, executor)
        seconds = time.perf_counter() - t0
    scale = configs[0].rl.runs and (50 / runs)
    print(f"grid: {len(configs)} figures, {n_runs} RL runs x {configs[0].rl.episodes} episodes "
          f"({runs} runs per curve), {executor.workers} workers")
    print(f"wall time: {seconds:.1f} s; projected for 50 runs per curve: {seconds * scale / 60:.1f} min "
          f"(at most 10 min wanted; 2 min the lanes' design goal on AVX-512)")


if __name__ == "__main__":
    main()
