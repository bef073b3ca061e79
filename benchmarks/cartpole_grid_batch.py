"""Wall time of the cart-pole RL grid through the batch path (lanes + compiled search), 2 processes.

    OMP_NUM_THREADS=1 python benchmarks/cartpole_grid_batch.py [--fraction 0.1] [--check 1]

Every RL run of the built-in paper configs (cartpole-fig2, -fig2-run1, -fig3a, -fig3b, -fig4a,
-fig4a-teach-start, -fig4b: 48 curves x 50 runs x 1000 episodes, the mean policy evaluated
every 10 episodes), split over ``--workers`` processes, each running its share through
:func:`soaprl.tasks.cartpole.batch.run_training_pairs` in one lane batch. The teaching stage
is not rerun: rewards are the stored ones of docs/results/cartpole/teaching (teacher seeds
0-4, run j uses seed j mod 5 as the sweep does), and reuse curves start from an LQR fit
(a balancing policy) in place of the taught policy, which is not stored there. The grid's
cost is proportional to its runs, so ``--fraction f`` runs that share of each curve's runs
and projects the whole grid. ``--check k`` also runs k runs per curve through the per-run
path (``run_training``) and reports how many curves differ, and where.

Until the lead's sweep calls the batch path this times the RL stage only (no results store).
On a machine shared with other jobs the wall time measures the scheduler too; the busier
worker's CPU time is what the wall time would be on otherwise idle cores, and is printed too.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import multiprocessing as mp  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TEACHING = ROOT / "docs/results/cartpole/teaching"
FIGURES = ("cartpole-fig2", "cartpole-fig2-run1", "cartpole-fig3a", "cartpole-fig3b", "cartpole-fig4a",
           "cartpole-fig4a-teach-start", "cartpole-fig4b")


def grid_pairs(fraction: float) -> list[tuple]:
    """(TrainConfig, run index, curve label) of the grid's runs (a share of each curve's)."""
    from soaprl.experiments.config import builtin_config
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig
    from soaprl.tasks.cartpole.selftest import balancing_theta

    seed_dirs = {int(p.name.split("seed")[1].split("-")[0]): p for p in TEACHING.iterdir() if p.is_dir()}
    stand_in = tuple(float(v) for v in balancing_theta())
    pairs = []
    for name in FIGURES:
        cfg = builtin_config(name)
        runs = max(1, round(cfg.rl.runs * fraction))
        seeds = cfg.teaching.seeds
        for ci, curve in enumerate(cfg.curves):
            for j in range(runs):
                seed = seeds[j % len(seeds)]
                reward = None
                if curve.reward != "baseline":
                    reward = LinearReward.load(seed_dirs[seed] / f"reward-{curve.reward}.json",
                                               task="cartpole").to_dict()
                config = TrainConfig(task=cfg.task, scenario=curve.scenario, reward=reward,
                                     reward_name=curve.reward, init_theta=stand_in if curve.reuse else None,
                                     method=cfg.rl.method, search=dict(cfg.rl.search),
                                     episodes=cfg.rl.episodes, eval_every=cfg.rl.eval_every,
                                     seed=cfg.rl.seed, roll_out_start=cfg.rl.roll_out_start)
                pairs.append((config, j, f"{name}/{ci}:{curve.reward}/{curve.scenario}/reuse={curve.reuse}"))
    return pairs


def _batch(share: list[tuple]) -> tuple[float, list]:
    from soaprl.tasks.cartpole.batch import run_training_pairs

    t = time.process_time()
    results = run_training_pairs([(c, j) for c, j, _ in share])
    steps = [int(r.steps.sum() + r.eval_steps.sum()) for r in results]
    return time.process_time() - t, [(r.steps, r.eval_steps, s) for r, s in zip(results, steps, strict=True)]


def _warm(_: int) -> None:
    # Load numba's caches (and the lanes' start-up check) in a worker before timing.
    from soaprl.rl.training import TrainConfig
    from soaprl.tasks.cartpole.batch import run_training_pairs

    run_training_pairs([(TrainConfig(episodes=3, eval_every=1), 0)])
    time.sleep(0.5)  # so that the other worker takes the other warm-up task


def _per_run(share: list[tuple]) -> list:
    from soaprl.rl.training import run_training

    return [(r.steps, r.eval_steps) for r in (run_training(c, j) for c, j, _ in share)]


def main() -> None:
    """Time the grid (or a share) through the batch path; optionally check against per-run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fraction", type=float, default=0.1, help="share of each curve's 50 runs")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--check", type=int, default=0, help="runs per curve also run per-run")
    args = parser.parse_args()
    pairs = grid_pairs(args.fraction)
    shares = [pairs[w :: args.workers] for w in range(args.workers)]
    ctx = mp.get_context("spawn")
    with ctx.Pool(args.workers) as pool:
        pool.map(_warm, range(args.workers), chunksize=1)
        t0 = time.perf_counter()
        out = pool.map(_batch, shares)
        wall = time.perf_counter() - t0
    steps = sum(s for _, res in out for _, _, s in res)
    cpu = max(c for c, _ in out)  # the busier worker's CPU seconds: the wall time on free cores
    curves = len({label for _, _, label in pairs})
    scale = 1.0 / args.fraction
    print(f"grid: {curves} curves, {len(pairs)} RL runs x 1000 episodes (eval every 10), "
          f"{args.workers} processes")
    print(f"wall {wall:.1f} s for {steps / 1e9:.2f} G steps ({steps / wall / 1e6:.1f} M steps/s); "
          f"projected for 50 runs per curve: {wall * scale:.0f} s ({wall * scale / 60:.1f} min)")
    print(f"CPU of the busier worker {cpu:.1f} s (the wall time on {args.workers} otherwise idle cores); "
          f"projected: {cpu * scale:.0f} s ({cpu * scale / 60:.1f} min)")
    if args.check:
        by_label: dict[str, list] = {}
        flat = [None] * len(pairs)
        for w, (_, res) in enumerate(out):
            for k, item in enumerate(res):
                flat[w + k * args.workers] = item
        chosen = [i for i, (_, j, _) in enumerate(pairs) if j < args.check]
        with ctx.Pool(args.workers) as pool:
            want = pool.map(_per_run, [[pairs[i]] for i in chosen])
        for i, w in zip(chosen, want, strict=True):
            got = flat[i]
            same = np.array_equal(got[0], w[0][0]) and np.array_equal(got[1], w[0][1])
            first = None if same else int(np.argmax(got[0] != w[0][0]))
            by_label.setdefault(pairs[i][2], []).append(first)
        differ = {k: v for k, v in by_label.items() if any(x is not None for x in v)}
        same = sum(x is None for v in by_label.values() for x in v)
        print(f"check: {len(chosen)} runs ({args.check} per curve) against run_training: {same} identical; "
              f"differing (curve: first differing episode per run): {differ or 'none'}")


if __name__ == "__main__":
    main()
