"""Wall time of the cart-pole studies: the paper grid measured, the coming ones projected, where time goes.

    python benchmarks/full_grid.py                 # the whole grid (50 runs x 1000 episodes per curve)
    python benchmarks/full_grid.py --fraction 0.2  # 10 runs per curve, the RL stage scaled up by 5

1. The paper grid (every built-in cart-pole figure, teaching stage included) runs with
   ``--fraction`` of each curve's runs; the teaching stage runs whole (it does not scale with
   runs), the RL stage's wall time is scaled by 1 / fraction. Every curve's runs are
   independent, so the RL stage's cost is proportional to its number of runs.
2. The budget of each study at full scale: the grid's two parts as measured (the paper's 48
   curves, and soaprl's variant curves beside them: Bradley-Terry and the absorbing end, taught
   from the same sessions), split by their runs' measured job seconds, and the cart-pole's
   robustness study (teacher conditions x teacher seeds x the study's reward rows x absorbing
   off/on x 2 starts, as `make rerun` runs it) projected from the measured CPU seconds per
   learned-reward run. The REIRL eps sweeps, transfer and plateau scripts run no cart-pole RL
   (about a minute in all; `make rerun` measures everything, README "Budget"); the examples'
   robustness study runs on the generic gymnasium path (benchmarks/lanes_throughput.py).
3. Where the RL stage's time goes, measured on one core in this process: the lanes' episode
   kernel split into env physics, grid features, and policy / reward weight products
   (:func:`soaprl.tasks.cartpole.lanes.component_seconds`), the search updates (compiled
   PoWER ask/tell plus lane refills and noise draws: runs of 1-step episodes), and the rest
   (the workers' start-up: imports, numba cache loads, start-up checks, measured in a fresh
   process and counted once, not scaled with the runs; Python: job dispatch, results store).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sqlite3
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from soaprl.cli.reproduce import reproduce_configs
from soaprl.executors import LocalExecutor
from soaprl.experiments.config import VARIANT_REWARDS
from soaprl.experiments.robustness import DEFAULT_REWARDS, STARTS
from soaprl.experiments.sweep import run_sweep

LEARNED = ("soap", "reirl", "reirlp", *VARIANT_REWARDS)  # every curve with a learned reward


def _cpu() -> float:
    # CPU seconds of this process and of its finished children (the executor's workers are
    # joined when a batch of jobs ends, so their time is counted once they are gone).
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


class _Phases:
    """A sweep progress that records each stage's wall time and CPU time."""

    def __init__(self) -> None:
        self.walls: dict[str, float] = defaultdict(float)
        self.cpus: dict[str, float] = defaultdict(float)
        self._t = self._c = 0.0
        self._what = ""

    def start(self, what: str, total: int, done_before: int) -> None:  # noqa: D102
        self._what, self._t, self._c = what, time.perf_counter(), _cpu()

    def advance(self) -> None:  # noqa: D102
        pass

    def end(self) -> None:  # noqa: D102
        self.walls[self._what] += time.perf_counter() - self._t
        self.cpus[self._what] += _cpu() - self._c


def _jobs(db: Path) -> list[dict]:
    conn = sqlite3.connect(db)
    try:
        rows = conn.execute("SELECT kind, payload, result, seconds FROM jobs").fetchall()
    finally:
        conn.close()
    out = []
    for kind, payload, result, seconds in rows:
        p, r = json.loads(payload), json.loads(result)
        row = {"kind": kind, "seconds": float(seconds)}
        if kind == "train":
            c = p["config"]
            row.update(reward=c["reward_name"], reuse=c.get("init_theta") is not None,
                       episodes=int(c["episodes"]),
                       steps=int(sum(r["steps"]) + sum(r["eval_steps"])),
                       evals=len(r["eval_steps"]))
        out.append(row)
    return out


def _rates() -> dict[str, float]:
    """Single-core figures of the parts of an RL run (see the module doc, item 3)."""
    from soaprl.rl.simd import WIDTH
    from soaprl.rl.training import TrainConfig
    from soaprl.tasks.cartpole.batch import run_training_batch
    from soaprl.tasks.cartpole.lanes import component_seconds
    from soaprl.tasks.cartpole.selftest import run_lanes, workload

    out: dict[str, float] = {}
    for kind, linear in (("learned", True), ("baseline", False)):
        wl = workload(200, seed=0, max_steps=5000)
        wl["linear"][:] = linear
        # A sweep's batch holds the rewards of several teacher seeds: per-lane reward weights.
        wl["ws"] = np.random.default_rng(1).normal(size=wl["ws"].shape)
        steps = int(run_lanes(wl)[0].sum())
        t = time.thread_time()
        for _ in range(3):
            run_lanes(wl)
        out[f"lanes_{kind}_steps_per_s"] = 3 * steps / (time.thread_time() - t)
    parts = component_seconds(200_000, mode=1)
    lane_steps = 200_000 * WIDTH
    out.update({f"{k}_s_per_step": v / lane_steps for k, v in parts.items()})
    cfg = TrainConfig(episodes=300, eval_every=10, max_steps=1)
    run_training_batch(cfg, range(2))
    t = time.thread_time()
    res = run_training_batch(cfg, range(16))
    episodes = sum(len(r.steps) + len(r.eval_steps) for r in res)
    out["search_s_per_episode"] = (time.thread_time() - t) / episodes
    # A worker's start: spawn, imports, numba's cache loads, the start-up checks, a first batch.
    code = ("from soaprl.rl.training import TrainConfig\n"
            "from soaprl.tasks.cartpole.batch import run_training_pairs\n"
            "run_training_pairs([(TrainConfig(episodes=3, eval_every=1), 0)])\n")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, "-c", code], check=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    out["worker_start_s"] = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return out


def main() -> None:
    """Run the grid (or a fraction of it), print its times, the study budget and the shares."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fraction", type=float, default=1.0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None, help="keep the results here")
    parser.add_argument("--robust-teachers", type=int, default=10,
                        help="robustness study: teacher variants (4 mistake rates + 6 B-Pref presets)")
    parser.add_argument("--robust-seeds", type=int, default=5,
                        help="robustness study: teacher seeds each (5: the committed study, make rerun)")
    parser.add_argument("--robust-runs", type=int, default=1, help="robustness study: RL runs per session")
    parser.add_argument("--robust-episodes", type=int, default=1000, help="robustness study: RL episodes")
    args = parser.parse_args()
    from soaprl.tasks.cartpole.selftest import lanes_choice

    lanes_choice()  # the vector target's start-up check (measured once per CPU) before the clock
    configs = reproduce_configs("cartpole", False, [], [])
    full_runs = configs[0].rl.runs
    runs = max(1, round(full_runs * args.fraction))
    scale = full_runs / runs
    configs = [replace(c, rl=replace(c.rl, runs=runs)) for c in configs]
    executor = LocalExecutor(args.workers)
    phases = _Phases()
    stats: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        t0 = time.perf_counter()
        run_sweep(configs, out, executor, progress=phases, stats=stats)
        seconds = time.perf_counter() - t0
        jobs = _jobs(out / "results.db")
    load = os.getloadavg()[0]
    teach_wall, rl_wall = phases.walls["teaching"], phases.walls["RL runs"]
    teach_cpu, rl_cpu = phases.cpus["teaching"], phases.cpus["RL runs"]
    train = [j for j in jobs if j["kind"] == "train"]
    teach = [j for j in jobs if j["kind"] != "train"]
    workers = executor.workers
    n_curves = sum(len(c.curves) for c in configs)
    print(f"grid: {len(configs)} figures, {n_curves} curves x {runs} runs x {configs[0].rl.episodes} "
          f"episodes ({len(train)} distinct RL runs, {len(teach)} teaching jobs), {workers} workers")
    print(f"measured: wall {seconds:.1f} s at load {load:.1f} (teaching {teach_wall:.1f} s, RL "
          f"{rl_wall:.1f} s); CPU teaching {teach_cpu:.1f} s, RL {rl_cpu:.1f} s")
    longest_teach = max((j["seconds"] for j in teach), default=0.0) * (teach_cpu / max(1e-9, sum(
        j["seconds"] for j in teach)))

    def idle_wall(rl_s: float, teach_s: float) -> float:
        # On idle cores: CPU spread evenly over the workers (a teaching stage no shorter than
        # its longest job).
        return rl_s / workers + max(teach_s / workers, longest_teach if teach_s else 0.0)

    # The workers' start-up does not grow with the runs: only the rest of the RL stage is scaled.
    rates = _rates()
    start_cpu = min(rl_cpu, workers * rates["worker_start_s"])
    rl_full = start_cpu + (rl_cpu - start_cpu) * scale
    grid_wall = teach_wall + (seconds - teach_wall - rl_wall) + rl_wall * scale
    print(f"projected for {full_runs} runs per curve: {grid_wall / 60:.1f} min wall at this load; "
          f"{idle_wall(rl_full, teach_cpu) / 60:.1f} min on {workers} idle cores (CPU / {workers}; the "
          f"workers' start-up, {rates['worker_start_s']:.1f} s CPU each, counted once)")

    # 2. Budget: CPU seconds per run by curve kind (job seconds are wall clock: rescaled so
    # they add up to the RL stage's measured CPU).
    to_cpu = (rl_cpu - start_cpu) / max(1e-9, sum(j["seconds"] for j in train))
    per: dict[tuple[str, bool], list[dict]] = defaultdict(list)
    for j in train:
        per[("learned" if j["reward"] in LEARNED else "baseline", j["reuse"])].append(j)
    cost = {k: to_cpu * sum(j["seconds"] for j in v) / len(v) for k, v in per.items()}
    # The paper's curves and soaprl's variants beside them, split by their runs' job seconds.
    variant_s = sum(j["seconds"] for j in train if j["reward"] in VARIANT_REWARDS)
    variant_share = variant_s / max(1e-9, sum(j["seconds"] for j in train))
    n_paper = sum(1 for c in configs for k in c.curves if k.reward not in VARIANT_REWARDS)
    n_variant = n_curves - n_paper
    study_cpu = {  # (RL CPU s, teaching CPU s) at full scale
        f"paper grid: {n_paper} curves (measured)": (rl_full * (1 - variant_share), teach_cpu),
        f"soaprl's variant curves beside them: {n_variant} (measured, same teaching)":
            (rl_full * variant_share, 0.0),
    }
    sessions = args.robust_teachers * args.robust_seeds
    # The study's reward rows x absorbing off/on, the baseline row, x its 2 starts.
    robust_runs = sessions * (len(DEFAULT_REWARDS) * 2 + 1) * len(STARTS) * args.robust_runs
    c_robust = (cost.get(("learned", False), 0.0) + cost.get(("learned", True), 0.0)) / 2
    c_robust *= args.robust_episodes / configs[0].rl.episodes
    teach_per_job = teach_cpu / max(1, len(teach))
    study_cpu[f"robustness study, cart-pole ({sessions} sessions, {robust_runs} runs x "
              f"{args.robust_episodes} episodes)"] = (robust_runs * c_robust, sessions * teach_per_job)
    print("CPU seconds per run: " + ", ".join(f"{k[0]}{' from the taught policy' if k[1] else ''} {v:.2f} s"
                                              for k, v in sorted(cost.items()))
          + f"; per teaching job {teach_per_job:.1f} s")
    print(f"budget (full scale; CPU min, and wall min on {workers} idle cores):")
    tot_cpu = tot_wall = 0.0
    for name, (rl_s, teach_s) in study_cpu.items():
        wall = idle_wall(rl_s, teach_s)
        tot_cpu += rl_s + teach_s
        tot_wall += wall
        print(f"   {name:88s} {(rl_s + teach_s) / 60:6.1f} {wall / 60:6.1f}")
    print(f"   {'all of them':88s} {tot_cpu / 60:6.1f} {tot_wall / 60:6.1f}")

    # 3. Shares of the RL stage's CPU time (as measured, at this fraction).
    learned_steps = sum(j["steps"] for j in train if j["reward"] in LEARNED)
    base_steps = sum(j["steps"] for j in train if j["reward"] not in LEARNED)
    episodes = sum(j["episodes"] + j["evals"] for j in train)
    kernel = (learned_steps / rates["lanes_learned_steps_per_s"]
              + base_steps / rates["lanes_baseline_steps_per_s"])
    parts = {k[: -len("_s_per_step")]: v for k, v in rates.items() if k.endswith("_s_per_step")}
    split = sum(parts.values())
    search = episodes * rates["search_s_per_episode"]
    shares = {f"episode kernel: {k}": kernel * v / split for k, v in parts.items()}
    shares["search updates (compiled ask/tell, lane refills, noise draws)"] = search
    shares[f"worker start-up ({workers} x: imports, numba cache loads, start-up checks)"] = start_cpu
    rest = max(0.0, rl_cpu - kernel - search - start_cpu)
    shares["Python and the rest (job dispatch, results store, per-batch set-up)"] = rest
    print(f"where the RL stage's {rl_cpu:.0f} CPU s went ({learned_steps + base_steps:,} steps, {episodes:,} "
          f"episodes; lanes {rates['lanes_learned_steps_per_s'] / 1e6:.1f} M steps/s learned, "
          f"{rates['lanes_baseline_steps_per_s'] / 1e6:.1f} M baseline, one core):")
    for name, s in shares.items():
        print(f"   {name:72s} {100 * s / rl_cpu:5.1f}%")


if __name__ == "__main__":
    main()
