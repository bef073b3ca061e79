"""The start-up check of the lane kernel: agree with the 4x4 kernel, and be faster, or not used.

`lanes_choice` runs once per process (through `soaprl.rl.simd.choose`): a fixed
mixed workload (random, perturbed-LQR and LQR-like policies, both rewards, four scenarios'
parameters) through `lane_episodes` and through the single-episode kernel. The
lanes are used only if every episode has the same steps and failure flag, returns agree to
1e-9 relative, and the lanes take less CPU time. About 0.1 s, plus compilation on a cold
numba cache.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from soaprl.rl.rollout import kernel_grid
from soaprl.rl.simd import Choice, choose, timed
from soaprl.tasks.cartpole.features import cartpole_policy_features
from soaprl.tasks.cartpole.kernels import cartpole_episode_4x4
from soaprl.tasks.cartpole.lanes import lane_episodes
from soaprl.tasks.cartpole.physics import CartPoleParams
from soaprl.tasks.cartpole.teacher import LQRController


@lru_cache(maxsize=1)
def balancing_theta() -> np.ndarray:
    """Least-squares fit of the 256-feature policy to LQR near upright (a balancing policy)."""
    spec = cartpole_policy_features()
    lqr = LQRController(CartPoleParams())
    states = np.random.default_rng(0).uniform([-1, -1, -0.15, -1], [1, 1, 0.15, 1], size=(2000, 4))
    theta, *_ = np.linalg.lstsq(spec.batch(states), np.array([lqr(s)[0] for s in states]), rcond=None)
    return theta


def workload(n: int, seed: int = 0, max_steps: int = 2000) -> dict[str, np.ndarray]:
    """n mixed episodes: starts, params, thetas, reward weights, linear flags, step caps."""
    rng = np.random.default_rng(seed)
    base = balancing_theta()
    kinds = np.arange(n) % 3
    thetas = np.where(kinds[:, None] == 0, 3.0 * rng.normal(size=(n, 256)),
                      base + np.where(kinds[:, None] == 1, 0.3, 0.03) * rng.normal(size=(n, 256)))
    starts = np.zeros((n, 4))
    starts[:, 0] = rng.uniform(-1.0, 1.0, n)
    starts[:, 3] = rng.uniform(-0.8, 0.8, n)
    masses = [CartPoleParams().scaled(masspole=mp, masscart=mc).as_array()
              for mp, mc in ((1.0, 1.0), (2.0, 1.0), (1.0, 2.0), (2.0, 2.0))]
    return {
        "starts": starts,
        "params": np.array([masses[i % 4] for i in range(n)]),
        "thetas": np.ascontiguousarray(thetas),
        "ws": np.tile(np.random.default_rng(seed + 1).normal(size=256), (n, 1)),
        "linear": np.arange(n) % 2 == 0,
        "max_steps": np.full(n, max_steps, dtype=np.int64),
    }


def run_lanes(wl: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(steps, returns, failed, lane-steps spent) of a workload on the lanes."""
    dims, centers, counts, iw, steps = kernel_grid(cartpole_policy_features())
    n = wl["starts"].shape[0]
    out = np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=np.bool_)
    spent = lane_episodes(wl["starts"], wl["params"], wl["thetas"], wl["ws"], wl["linear"], wl["max_steps"],
                          np.ascontiguousarray(centers[:, 0]), np.ascontiguousarray(steps[:, 0]),
                          np.ascontiguousarray(steps[:, 1]), dims, centers, counts, iw, steps, *out)
    return (*out, int(spent))


def run_single(wl: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, returns, failed) of a workload, episode by episode on the 4x4 kernel."""
    dims, centers, counts, iw, steps = kernel_grid(cartpole_policy_features())
    n = wl["starts"].shape[0]
    st, ret, fail = np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(n, dtype=np.bool_)
    none = np.empty((0, 4))
    for e in range(n):
        st[e], ret[e], fail[e] = cartpole_episode_4x4(
            wl["starts"][e], wl["params"][e], wl["thetas"][e], dims, centers, iw, steps, int(wl["linear"][e]),
            wl["ws"][e], dims, centers, counts, iw, steps, True, True, int(wl["max_steps"][e]), none)
    return st, ret, fail


def agree(a: tuple, b: tuple, rtol: float = 1e-9) -> bool:
    """Same steps and failure flags, returns within ``rtol`` (relative, floor 1)."""
    return bool(np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
                and np.all(np.abs(a[1] - b[1]) <= rtol * np.maximum(1.0, np.abs(b[1]))))


def _selftest() -> tuple[bool, float, float]:
    wl = workload(48)
    lanes = run_lanes(wl)
    single = run_single(wl)
    return agree(lanes, single), timed(lambda: run_lanes(wl)), timed(lambda: run_single(wl))


def measure(episodes: int = 200, repeat: int = 3) -> tuple[bool, float, float]:
    """(agree, CPU seconds of the lanes, of the single-episode kernel) on a mixed workload.

    What `soaprl.rl.simd_target` compares the candidate vector targets by (best of
    ``repeat`` calls each, after a first call that compiles): 200 episodes of up to 5000
    steps, about 0.6 M steps, so a call takes tens of milliseconds, not a few.
    """
    wl = workload(episodes, max_steps=5000)
    ok = agree(run_lanes(wl), run_single(wl))
    return ok, timed(lambda: run_lanes(wl), repeat), timed(lambda: run_single(wl), repeat)


def lanes_choice() -> Choice:
    """Whether this process runs cart-pole episodes on lanes (checked once, see module doc).

    The first use on a CPU also measures the candidate vector targets
    (`soaprl.rl.simd_target.ensure_measured`) unless ``SOAPRL_SIMD=0``.
    """
    import os

    from soaprl.rl import simd, simd_target

    if os.environ.get("SOAPRL_SIMD", "").strip() != "0" and "cartpole lanes" not in simd._CHOICES:
        simd_target.ensure_measured(simd.WIDTH, f"{__name__}:measure")
    return choose("cartpole lanes", _selftest)
