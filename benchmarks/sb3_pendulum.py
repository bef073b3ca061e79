"""SAC (stable-baselines3) under the SOAP reward vs under the env's reward, on the Pendulum example.

1. The simulated ``noisy`` teacher teaches the Pendulum example (examples/pendulum: swing up
   from hanging, then balance) once; its SOAP reward is learned online.
2. ``soaprl.train(..., engine="sb3-sac")`` trains S seeds x E episodes under the SOAP reward
   and S x E under Pendulum-v1's own reward; PoWER (the linear engine) does the same budget
   under both rewards, for the figure. Every run goes into one results store.
3. Printed: the env's return of each run's final deterministic policy (mean +- std over the
   seeds), the executed return of the last 5 training episodes, wall time; the figure
   ``compare.png`` draws every stored curve side by side.

    python benchmarks/sb3_pendulum.py [--seeds 5] [--episodes 30] [--out runs/bench-sb3-pendulum]

Re-running with the same ``--out`` reads finished runs back from the store.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import soaprl  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TASK = REPO / "examples" / "pendulum" / "pendulum.toml"


def main() -> None:
    """Teach, train SAC and PoWER under both rewards, print the final returns, draw the figure."""
    from soaprl.experiments.compare import plot_stored_runs

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="runs per reward and engine")
    parser.add_argument("--episodes", type=int, default=30, help="training episodes per run")
    parser.add_argument("--eval-every", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--teacher-seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=REPO / "runs" / "bench-sb3-pendulum")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    session = args.out / f"teach-seed{args.teacher_seed}.db"
    reward_file = session.with_suffix(".reward.json")
    t0 = time.perf_counter()
    if reward_file.exists():
        soap = soaprl.LinearReward.load(reward_file)
        taught = soaprl.read_session(session)
    else:
        result = soaprl.teach(TASK, teacher="noisy", seed=args.teacher_seed, session=session,
                              max_episodes=60)
        result.reward.save(reward_file)
        soap, taught = result.reward, result.session
    teach_s = time.perf_counter() - t0
    print(f"taught in {len(taught.episodes)} episodes ({teach_s:.1f} s); "
          f"last episode's env return {taught.episodes[-1].baseline_return:.1f}")
    store = args.out / "results.db"
    rows = []
    for engine in ("sb3-sac", "linear"):
        for name, reward in (("soap", soap), ("baseline", None)):
            t = time.perf_counter()
            res = soaprl.train(TASK, reward=reward, engine=engine, runs=args.seeds,
                               episodes=args.episodes, eval_every=args.eval_every,
                               workers=args.workers, out=store)
            final = res.final_env_returns()
            last = np.array([r.env_returns[-5:].mean() for r in res.runs])
            rows.append({
                "engine": "SAC" if engine == "sb3-sac" else "PoWER", "reward": name,
                "final_env_return_mean": float(final.mean()), "final_env_return_std": float(final.std()),
                "final_env_returns": [round(float(v), 1) for v in final],
                "executed_last5_mean": float(last.mean()), "wall_s": time.perf_counter() - t,
                "compute_s": float(sum(r.wall_time for r in res.runs)), "skipped": res.skipped,
            })
            print(json.dumps(rows[-1]))
    paths = plot_stored_runs(store, args.out / "compare",
                             title=f"Pendulum example: SAC and PoWER, {args.seeds} seeds")
    print(f"\n| engine | reward | final env return (mean +- std over {args.seeds} seeds) | "
          "last 5 executed | compute s |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['engine']} | {r['reward']} | {r['final_env_return_mean']:.1f} +- "
              f"{r['final_env_return_std']:.1f} | {r['executed_last5_mean']:.1f} | {r['compute_s']:.0f} |")
    print(f"figure: {paths[0]}")


if __name__ == "__main__":
    main()
