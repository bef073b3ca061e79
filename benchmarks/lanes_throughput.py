"""Lane-batched cart-pole vs the single-episode kernel, and multiplexed PoWER vs per-run, side by side.

    OMP_NUM_THREADS=1 python benchmarks/lanes_throughput.py [--quick] [--skip-candidates]

Prints, each measured side by side in this one run (CPU time of the measuring thread, so
other jobs on a shared machine slow the wall clock but not the ratios; medians of repeats):

1. Kernel: the mixed workload of issue 14 (400 episodes of 8-5000 steps: random, perturbed
   and near-LQR policies, four mass settings, varied starts) through
   :func:`soaprl.tasks.cartpole.lanes.lane_episodes` and episode by episode through
   ``cartpole_episode_4x4``, with a learned reward on the policy grid, with the baseline
   reward, and half/half; agreement (steps, failure flags, returns to 1e-9) checked.
2. Two processes at once (wall clock): lanes vs the single-episode kernel, steps/s summed.
3. PoWER end to end: R runs x E episodes (16 x 1000, then 48 x 1000 = a sweep's batch;
   --quick 8 and 24 x 300) of the baseline and of a SOAP reward (teacher seed 0, docs/results)
   on the nominal scenario, per-run path (``run_training``) vs
   :func:`~soaprl.tasks.cartpole.batch.run_training_batch`, steps/s over exploration and
   evaluation episodes, how busy the lanes were (runs are sequential: with few runs per lane
   the last ones leave lanes idle), and how many runs have identical curves.
4. Every candidate vector target of the start-up check (:mod:`soaprl.rl.simd_target`: numba's
   host and haswell targets x 4 and 8 lanes), item 1 again in a subprocess built for each,
   the start-up check's choice marked; and the scalar engine (the fallback) end to end.
5. The generic gymnasium path: bare ``env.step`` of Pendulum-v1, GymRollout on the Pendulum
   task file (learned reward), gymnasium's vector envs stepped in lockstep where the installed
   gymnasium has one (``make_vec`` with ``vectorization_mode="vector_entry_point"``: only
   CartPole-v1, whose actions are discrete, so no soaprl task can use it) and the "sync" loop
   of envs every other env gets.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SOAP = next((ROOT / "docs/results/cartpole/teaching").glob("cartpole-noisy-seed0-*/reward-soap.json"))


def _workload(kind: str, n: int = 400):  # noqa: ANN202
    from soaprl.tasks.cartpole.selftest import workload

    wl = workload(n, seed=0, max_steps=5000)
    wl["linear"][:] = {"learned": True, "baseline": False}.get(kind, wl["linear"])
    return wl


def _cpu(fn) -> float:  # noqa: ANN001
    t = time.thread_time()
    fn()
    return time.thread_time() - t


def kernel_ratios(repeats: int) -> dict[str, dict[str, float]]:
    """Section 1: steps/s of lanes and the single-episode kernel, per reward kind."""
    from soaprl.tasks.cartpole.selftest import agree, run_lanes, run_single

    out = {}
    for kind in ("learned", "baseline", "mixed"):
        wl = _workload(kind)
        lanes, single = run_lanes(wl), run_single(wl)  # compile / load the cache
        ok = agree(lanes[:3], single)
        steps = int(single[0].sum())
        t_l, t_s = [], []
        for _ in range(repeats):  # interleaved, so drifts in machine load hit both
            t_s.append(_cpu(lambda: run_single(wl)))  # noqa: B023
            t_l.append(_cpu(lambda: run_lanes(wl)))  # noqa: B023
        ratios = [s / v for s, v in zip(t_s, t_l, strict=True)]
        out[kind] = {"steps": steps, "agree": ok, "single": steps / statistics.median(t_s),
                     "lanes": steps / statistics.median(t_l), "ratio": statistics.median(ratios),
                     "ratio_min": min(ratios), "ratio_max": max(ratios),
                     "utilisation": steps / lanes[3]}
    return out


def _proc(args: tuple[str, int, mp.Barrier]) -> float:
    which, reps, barrier = args
    from soaprl.tasks.cartpole.selftest import run_lanes, run_single

    wl = _workload("mixed")
    fn = run_lanes if which == "lanes" else run_single
    fn(wl)
    barrier.wait()
    t = time.perf_counter()
    for _ in range(reps):
        fn(wl)
    return time.perf_counter() - t


def two_processes(reps: int) -> dict[str, float]:
    """Section 2: both cores busy, wall clock; aggregate steps/s of each kernel."""
    from soaprl.tasks.cartpole.selftest import run_single

    steps = int(run_single(_workload("mixed"))[0].sum())
    ctx = mp.get_context("spawn")
    out = {}
    for which in ("single", "lanes"):
        with ctx.Manager() as manager:
            barrier = manager.Barrier(2)
            with ctx.Pool(2) as pool:
                walls = pool.map(_proc, [(which, reps, barrier)] * 2)
        out[which] = 2 * reps * steps / max(walls)
    out["ratio"] = out["lanes"] / out["single"]
    return out


def power_end_to_end(runs: int, episodes: int) -> dict[str, dict[str, float]]:
    """Section 3: per-run path vs multiplexed, CPU time, steps/s, identical curves."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig, run_training
    from soaprl.tasks.cartpole.batch import run_training_batch

    soap = LinearReward.load(SOAP, task="cartpole").to_dict()
    out = {}
    for name, cfg in (("baseline", TrainConfig(episodes=episodes, eval_every=10)),
                      ("soap", TrainConfig(reward=soap, reward_name="soap", episodes=episodes,
                                           eval_every=10))):
        run_training_batch(TrainConfig(episodes=3, eval_every=1, reward=cfg.reward), [0])  # compile
        got: list = []
        t_b = _cpu(lambda: got.extend(run_training_batch(cfg, range(runs))))  # noqa: B023
        want: list = []
        t_p = _cpu(lambda: want.extend(run_training(cfg, i) for i in range(runs)))  # noqa: B023
        steps = sum(int(w.steps.sum() + w.eval_steps.sum()) for w in want)
        same = sum(bool(np.array_equal(g.steps, w.steps) and np.array_equal(g.eval_steps, w.eval_steps))
                   for g, w in zip(got, want, strict=True))
        first = [int(np.argmax(g.steps != w.steps)) for g, w in zip(got, want, strict=True)
                 if not np.array_equal(g.steps, w.steps)]
        out[name] = {"steps": steps, "per_run": steps / t_p, "batch": steps / t_b, "ratio": t_p / t_b,
                     "identical_runs": same, "runs": runs, "first_differing_episode": first,
                     "utilisation": _utilisation([int(w.steps.sum() + w.eval_steps.sum()) for w in want])}
    return out


def _utilisation(run_steps: list[int]) -> float:
    # The lanes' busy share when each run stays in its lane to the end and a free lane takes
    # the next run in order (the batch path's rule): runs are sequential, so the last ones
    # leave lanes idle. An estimate from the runs' step counts.
    from soaprl.tasks.cartpole.lanes import LANES

    lanes = [0] * LANES
    for steps in run_steps:
        i = min(range(LANES), key=lanes.__getitem__)
        lanes[i] += steps
    return sum(run_steps) / (LANES * max(lanes))


def scalar_engine(runs: int, episodes: int) -> dict[str, float]:
    """Section 4b: the fallback (compiled search, per-run kernel) vs the per-run path."""
    from soaprl.rl.training import TrainConfig, run_training
    from soaprl.tasks.cartpole.batch import run_training_batch

    cfg = TrainConfig(episodes=episodes, eval_every=10)
    run_training_batch(cfg, [0], engine="scalar")
    t_b = _cpu(lambda: run_training_batch(cfg, range(runs), engine="scalar"))
    want: list = []
    t_p = _cpu(lambda: want.extend(run_training(cfg, i) for i in range(runs)))  # noqa: B023
    steps = sum(int(w.steps.sum() + w.eval_steps.sum()) for w in want)
    return {"per_run": steps / t_p, "scalar_engine": steps / t_b, "ratio": t_p / t_b}


def candidate_subprocess(cpu_name: str, width: int, repeats: int) -> dict:
    """Section 4a: section 1 in a subprocess built for one candidate target."""
    code = (
        f"import json, sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "import lanes_throughput as b\n"
        f"r = b.kernel_ratios({repeats})\n"
        "print('RESULT ' + json.dumps(r))\n"
    )
    env = {**os.environ, "SOAPRL_SIMD_WIDTH": str(width), "SOAPRL_SIMD_TUNE": "0"}
    env.pop("NUMBA_CPU_FEATURES", None)
    env.pop("NUMBA_CPU_NAME", None)
    if cpu_name != "host":
        env["NUMBA_CPU_NAME"] = cpu_name
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3000)
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")]
    if proc.returncode or not line:
        return {"error": proc.stderr[-1500:]}
    return {**json.loads(line[0][7:]), "subprocess_seconds": time.perf_counter() - t}


VEP = "vector_entry_point"


def generic_path(steps: int, repeats: int) -> dict[str, float]:
    """Section 5: env-steps/s of bare env.step, GymRollout, and vector envs (best of repeats)."""
    import gymnasium as gym

    sys.path.insert(0, str(Path(__file__).parent))
    import gym_rollout_throughput as g

    from soaprl.task import get_task

    rollout = g.with_reward(get_task(g.TASK_FILE))
    g.rollout_steps_per_second(rollout, 2 * rollout.max_steps)

    def vec_steps(env_id: str, n: int, mode: str) -> float:
        env = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode)
        env.reset(seed=0)
        acts = [env.action_space.sample() for _ in range(64)]
        k = max(1, steps // n)
        t0 = time.perf_counter()
        for i in range(k):
            env.step(acts[i % 64])  # autoreset: sub-envs restart as they end
        dt = time.perf_counter() - t0
        env.close()
        return k * n / dt

    def bare(env_id: str) -> float:
        env = gym.make(env_id)
        env.reset(seed=0)
        acts = [env.action_space.sample() for _ in range(64)]
        t0 = time.perf_counter()
        for i in range(steps):
            _, _, term, trunc, _ = env.step(acts[i % 64])
            if term or trunc:
                env.reset()
        dt = time.perf_counter() - t0
        env.close()
        return steps / dt

    cases = {
        "pendulum bare env.step": lambda: bare("Pendulum-v1"),
        "pendulum GymRollout (task file, learned reward)": lambda: g.rollout_steps_per_second(rollout, steps),
        "pendulum make_vec sync x8": lambda: vec_steps("Pendulum-v1", 8, "sync"),
        "cartpole-v1 bare env.step": lambda: bare("CartPole-v1"),
        "cartpole-v1 make_vec vector_entry_point x8": lambda: vec_steps("CartPole-v1", 8, VEP),
        "cartpole-v1 make_vec vector_entry_point x64": lambda: vec_steps("CartPole-v1", 64, VEP),
    }
    best = dict.fromkeys(cases, 0.0)
    for _ in range(repeats):  # interleaved, best of each
        for name, fn in cases.items():
            best[name] = max(best[name], fn())
    vec = [k for k, s in gym.registry.items() if s.vector_entry_point]
    return {**best, "envs_with_vector_entry_point": vec}


def main() -> int:
    """Run the sections; print the numbers; exit 1 if lanes or batch disagree."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, 8 x 300 PoWER")
    parser.add_argument("--skip-candidates", action="store_true",
                        help="skip the subprocesses of the candidate targets")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args()
    reps = 3 if args.quick else 5
    runs, episodes = (8, 300) if args.quick else (16, 1000)
    import llvmlite.binding as llvm

    from soaprl.rl import simd_target
    from soaprl.rl.simd import WIDTH
    from soaprl.tasks.cartpole.selftest import lanes_choice

    lanes_choice()  # the start-up check (measures the candidates once per CPU model)
    model = simd_target._cpu_model()
    target = os.environ.get("NUMBA_CPU_NAME", "host")
    print(f"CPU {model} ({llvm.get_host_cpu_name()}; numba target {target}), {WIDTH} lanes per vector")
    print(f"start-up check: {simd_target.describe()}")
    res: dict = {"kernel": kernel_ratios(reps)}
    print(f"1. kernel, one core (CPU time; median of {reps} interleaved repeats)")
    for kind, r in res["kernel"].items():
        print(f"   {kind:8s}: single-episode {r['single'] / 1e6:5.2f} M steps/s, "
              f"lanes {r['lanes'] / 1e6:5.2f} M steps/s, ratio {r['ratio']:.2f}x "
              f"(range {r['ratio_min']:.2f}-{r['ratio_max']:.2f}); "
              f"{r['steps']} steps, lane utilisation {r['utilisation']:.2f}, agree {r['agree']}")
    res["two_processes"] = two_processes(2 if args.quick else 4)
    r = res["two_processes"]
    print(f"2. two processes (wall): single-episode {r['single'] / 1e6:.2f} M steps/s, lanes "
          f"{r['lanes'] / 1e6:.2f} M steps/s, ratio {r['ratio']:.2f}x")
    res["power"] = {}
    for n in (runs, 3 * runs):  # 16 runs, and 48: a sweep's batch (experiments.runner.BATCH_SIZE)
        res["power"][n] = power_end_to_end(n, episodes)
        print(f"3. PoWER end to end, {n} runs x {episodes} episodes, eval every 10 (CPU time)")
        for name, r in res["power"][n].items():
            print(f"   {name:8s}: per-run {r['per_run'] / 1e6:.2f} M steps/s, "
                  f"multiplexed {r['batch'] / 1e6:.2f} M steps/s, ratio {r['ratio']:.2f}x; lanes busy "
                  f"{r['utilisation']:.2f} (est.); identical curves {r['identical_runs']}/{r['runs']} "
                  f"(first differing episodes {r['first_differing_episode']})")
    res["scalar_engine"] = scalar_engine(max(2, runs // 4), episodes)
    r = res["scalar_engine"]
    print(f"4b. fallback engine (compiled search, per-run kernel): "
          f"{r['scalar_engine'] / 1e6:.2f} M steps/s vs per-run {r['per_run'] / 1e6:.2f} M steps/s "
          f"({r['ratio']:.2f}x)")
    if not args.skip_candidates:
        chosen = simd_target.cached_choice()
        pick = (chosen["cpu_name"], int(chosen["width"])) if chosen else ("host", WIDTH)
        print("4a. every candidate target, section 1 in a subprocess built for it (CPU time):")
        res["candidates"] = {}
        for cand in simd_target.candidates():
            r = candidate_subprocess(*cand, reps)
            res["candidates"][f"{cand[0]} x{cand[1]}"] = r
            mark = "  <- the start-up check's choice" if cand == pick else ""
            if "error" in r:
                print(f"   {cand[0]:8s} x{cand[1]:<2d}: failed: {r['error'][-300:]}")
                continue
            kinds = ("learned", "baseline", "mixed")
            print(f"   {cand[0]:8s} x{cand[1]:<2d}: " + ", ".join(
                f"{k} {r[k]['lanes'] / 1e6:5.2f} M ({r[k]['ratio']:.2f}x)" for k in kinds)
                + f"; agree {all(r[k]['agree'] for k in kinds)}{mark}")
    res["generic"] = generic_path(4000 if args.quick else 20000, reps)
    r = res["generic"]
    print("5. generic gymnasium path, env-steps/s (wall, best of repeats):")
    for name, v in r.items():
        if isinstance(v, float):
            print(f"   {name:48s} {v:10.0f}")
    print("   envs with a vector_entry_point in this gymnasium: "
          + ", ".join(r["envs_with_vector_entry_point"]))
    if args.json:
        args.json.write_text(json.dumps(res, indent=1, default=str))
    ok = all(r["agree"] for r in res["kernel"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
