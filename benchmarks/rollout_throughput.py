"""Steps per second: a plain gymnasium loop with numpy features vs the compiled episode kernel.

Both step the same cart-pole physics with the same 256-feature RBF policy and a learned
reward over the same 256 features, from the same start, with the same weights, and must agree
on the episode. The loop is the kind people write around gymnasium: ``env.step`` plus numpy
features (per-dimension Gaussians, outer product, normalization) and two dot products per step.

    OMP_NUM_THREADS=1 python benchmarks/rollout_throughput.py [--episodes N]

Prints steps/s of each path, their ratio (required >= 50, goal 100) and peak memory. Exits 1
if the ratio is below 50 or the two paths disagree.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402

from soaprl.features import RBFSpec  # noqa: E402
from soaprl.objectives.reward import LinearReward  # noqa: E402
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv  # noqa: E402
from soaprl.tasks.cartpole.features import cartpole_policy_features  # noqa: E402
from soaprl.tasks.cartpole.physics import CartPoleParams  # noqa: E402
from soaprl.tasks.cartpole.rollout import make_cartpole_rollout  # noqa: E402
from soaprl.tasks.cartpole.scenarios import SCENARIOS  # noqa: E402
from soaprl.tasks.cartpole.teacher import LQRController  # noqa: E402

REQUIRED_RATIO = 50.0


def numpy_features(spec: RBFSpec, state: np.ndarray) -> np.ndarray:
    """Separable normalized RBF features in plain numpy (what a gymnasium user writes)."""
    phi = np.ones(1)
    for d, centers, width in zip(spec.dims, spec.centers, spec.widths, strict=True):
        g = np.exp(-0.5 * ((state[d] - np.asarray(centers)) / width) ** 2)
        phi = np.outer(phi, g / g.sum()).ravel()
    return phi


def balancing_theta(spec: RBFSpec) -> np.ndarray:
    """Weights that balance the whole episode (an RBF fit of the LQR controller)."""
    lqr = LQRController(CartPoleParams())
    states = np.random.default_rng(0).uniform([-1, -1, -0.15, -1], [1, 1, 0.15, 1], (4000, 4))
    theta, *_ = np.linalg.lstsq(spec.batch(states), [lqr(s)[0] for s in states], rcond=None)
    return theta


def python_loop(env, spec, theta, w, features) -> tuple[int, float]:  # noqa: ANN001
    """One episode stepped from Python; returns (steps, learned return)."""
    obs, _ = env.reset()
    steps, ret = 0, 0.0
    while True:
        phi = features(spec, obs)
        action = np.clip(theta @ phi, -1.0, 1.0)
        ret += float(w @ phi)
        obs, _, terminated, truncated, _ = env.step(np.array([action]))
        steps += 1
        if terminated or truncated:
            return steps, ret


def main() -> int:
    """Run the comparison; print the numbers; exit 1 below the required ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=2, help="Python-loop episodes (5000 steps)")
    args = parser.parse_args()
    spec = cartpole_policy_features()
    theta = balancing_theta(spec)
    w = np.random.default_rng(1).normal(size=spec.n_features)
    reward = LinearReward(spec, w, "cartpole")
    scenario = SCENARIOS["nominal"]
    env = ContinuousCartPoleEnv(**scenario.env_options)
    rollout = make_cartpole_rollout(scenario.env_options, reward=reward)

    rollout.run(theta)  # compile / load the cache outside the timing
    t = time.perf_counter()
    py_steps, py_ret = 0, 0.0
    for _ in range(args.episodes):
        s, r = python_loop(env, spec, theta, w, numpy_features)
        py_steps, py_ret = py_steps + s, r
    py_time = time.perf_counter() - t

    t = time.perf_counter()
    spec_steps = 0
    for _ in range(max(1, args.episodes // 2)):
        spec_steps += python_loop(env, spec, theta, w, lambda sp, s: sp(s))[0]
    spec_time = time.perf_counter() - t

    n_fast = max(20, 50 * args.episodes)
    t = time.perf_counter()
    fast_steps = 0
    for _ in range(n_fast):
        out = rollout.run(theta)
        fast_steps += out.steps
    fast_time = time.perf_counter() - t

    # Peak memory in a separate pass: tracing every allocation slows the Python loop ~10x.
    peaks = []
    for run_once in (lambda: python_loop(env, spec, theta, w, numpy_features),
                     lambda: rollout.run(theta)):
        tracemalloc.start()
        run_once()
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()

    agree = out.steps == py_steps // args.episodes and abs(out.ret - py_ret) <= 1e-8 * max(
        1.0, abs(py_ret)
    )
    py_rate, spec_rate, fast_rate = py_steps / py_time, spec_steps / spec_time, fast_steps / fast_time
    ratio = fast_rate / py_rate
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"episode: {out.steps} steps, learned return {out.ret:.6f} (python loop "
          f"{py_ret:.6f}); paths agree: {agree}")
    print(f"gymnasium loop + numpy features : {py_rate:12,.0f} steps/s")
    print(f"gymnasium loop + soaprl spec()  : {spec_rate:12,.0f} steps/s  (compiled features)")
    print(f"compiled episode kernel         : {fast_rate:12,.0f} steps/s")
    print(f"ratio kernel / numpy loop       : {ratio:12.1f}x  (required >= {REQUIRED_RATIO:.0f}, "
          f"goal 100)")
    print(f"ratio kernel / spec() loop      : {fast_rate / spec_rate:12.1f}x")
    print(f"peak traced memory of an episode: numpy loop {peaks[0] / 1e3:.1f} kB, kernel "
          f"{peaks[1] / 1e3:.1f} kB; peak RSS of the process {rss:.0f} MB")
    return 0 if ratio >= REQUIRED_RATIO and agree else 1


if __name__ == "__main__":
    sys.exit(main())
