"""PoWER, CEM and restarts as numba functions over arrays, for many runs in one compiled loop.

These mirror `soaprl.rl.search.Power`, `CEM` and
`Restarting` rule for rule (their docstrings state the rules), so a
lane-batched driver can advance many independent runs without returning to Python per
episode. Each run r owns row r of every array; a run's state is:

- ``mean[r]``, ``sigma[r]``: the Gaussian (``theta0[r]`` and ``sigma0`` after a (re)start);
- ``mem_theta[r, i]``, ``mem_ret[r, i]``, ``mem_arrival[r, i]``: PoWER's kept rollouts (at
  most ``n_best``), or CEM's current generation (at most ``population``);
- ``st[r]``: the scalars in the `ST_FIELDS` order;
- ``hist[r]``: a ring of the last ``patience + 1`` best returns (the restart test);
- ``cfg[r]``: the settings in the `CFG_FIELDS` order (`config_row`).

Exploration noise is not drawn here: callers pass the run's next ``standard_normal(n)``
row, drawn in Python from the run's own ``np.random.Generator`` exactly as the per-run path
draws it, so both paths explore with the same numbers.

Same rules, not the same bits: the per-run path sums ``u @ thetas`` through BLAS in heap
order, these loops sum in slot order, so means agree to round-off (about 1e-16 relative);
CEM's elite mean and standard deviation follow numpy's summation order and agree exactly.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError
from soaprl.rl.search import SUCCESS_DOWN, SUCCESS_UP

#: Per-run scalars in ``st``.
ST_FIELDS = ("best", "worst", "best_failed", "restarts", "arrivals", "kept", "hist_len", "seen_failure",
             "floor")
BEST, WORST, BEST_FAILED, RESTARTS, ARRIVALS, KEPT, HIST_LEN, SEEN_FAILURE, FLOOR = range(len(ST_FIELDS))
#: Per-run settings in ``cfg``.
CFG_FIELDS = ("method", "sigma0", "sigma_min", "sigma_decay", "adapt", "n_best", "transform",
              "beta", "population", "n_elite", "smoothing", "patience", "tol", "cap_ties",
              "floor_at_start", "success_rule")
(METHOD, SIGMA0, SIGMA_MIN, SIGMA_DECAY, ADAPT, N_BEST, TRANSFORM, BETA, POPULATION, N_ELITE,
 SMOOTHING, PATIENCE, TOL, CAP_TIES, FLOOR_AT_START, SUCCESS_RULE) = range(len(CFG_FIELDS))
POWER = 0.0
CEM = 1.0


def config_row(method: str, options: dict[str, Any], patience: int, tol: float) -> np.ndarray:
    """The ``cfg`` row of a search: ``method`` with resolved ``options`` and restart settings."""
    row = np.zeros(len(CFG_FIELDS))
    row[PATIENCE] = patience
    row[TOL] = tol
    if method == "power":
        row[METHOD] = POWER
        row[CAP_TIES] = 1.0 if options.get("cap_ties") else 0.0
        row[FLOOR_AT_START] = 1.0 if options.get("floor_at_start") else 0.0
        row[SUCCESS_RULE] = 1.0 if options.get("success_rule") else 0.0
        row[SIGMA0] = options["sigma"]
        row[SIGMA_MIN] = options["sigma_min"]
        row[SIGMA_DECAY] = options["sigma_decay"]
        row[ADAPT] = 1.0 if options["adapt"] else 0.0
        row[N_BEST] = options["n_best"]
        if options["transform"] not in ("exp", "shift"):
            raise SoaprlError(f"unknown return transform {options['transform']!r}")
        row[TRANSFORM] = 0.0 if options["transform"] == "exp" else 1.0
        row[BETA] = options["beta"]
    elif method == "cem":
        row[METHOD] = CEM
        row[SIGMA0] = options["sigma"]
        row[SIGMA_MIN] = options["sigma_min"]
        row[POPULATION] = options["population"]
        # Python's round (halves to even), as CEM.tell computes it.
        row[N_ELITE] = max(1, int(round(options["elite_frac"] * options["population"])))
        row[SMOOTHING] = options["smoothing"]
    else:
        raise SoaprlError(f"unknown search method {method!r}")
    return row


def memory_size(cfg: np.ndarray) -> int:
    """Slots ``mem_*`` need for these ``cfg`` rows (n_best or population, the largest)."""
    cfg = np.atleast_2d(cfg)
    return int(max(1, cfg[:, N_BEST].max(), cfg[:, POPULATION].max()))


@njit(cache=True, error_model="numpy")
def start(r, cfg, theta0, mean, sigma, st, hist):  # noqa: ANN001
    """(Re)start run r: mean theta0, sigma sigma0, empty memory and restart history."""
    n = mean.shape[1]
    for k in range(n):
        mean[r, k] = theta0[r, k]
        sigma[r, k] = cfg[r, SIGMA0]
    st[r, BEST] = -np.inf
    st[r, WORST] = np.inf
    st[r, BEST_FAILED] = 1.0
    st[r, ARRIVALS] = 0.0
    st[r, KEPT] = 0.0
    st[r, HIST_LEN] = 0.0
    st[r, SEEN_FAILURE] = 0.0
    st[r, FLOOR] = -np.inf


@njit(cache=True, error_model="numpy")
def ask(r, mean, sigma, noise, out):  # noqa: ANN001
    """out = mean + sigma * noise (noise: the run's next standard_normal(n) row)."""
    for k in range(mean.shape[1]):
        out[k] = mean[r, k] + sigma[r, k] * noise[k]


@njit(cache=True, error_model="numpy")
def _power_tell(r, theta, ret, terminated, cfg, mean, sigma, mem_theta, mem_ret, mem_arrival, st,  # noqa: ANN001
                u):
    n = mean.shape[1]
    n_best = int(cfg[r, N_BEST])
    arrival = st[r, ARRIVALS]
    st[r, ARRIVALS] = arrival + 1.0
    kept = int(st[r, KEPT])
    slot = -1
    # cap_ties (Power's docstring): an entry that ran to the cap is stored with arrival + 0.5
    # (arrivals are distinct integers, so their order, which the rules compare, is unchanged).
    cap_ties = cfg[r, CAP_TIES] > 0.0
    if cap_ties and terminated:
        st[r, SEEN_FAILURE] = 1.0
    all_capped = cap_ties and st[r, SEEN_FAILURE] > 0.0 and not terminated and kept >= n_best
    if all_capped:
        for i in range(kept):
            if mem_arrival[r, i] == math.floor(mem_arrival[r, i]):
                all_capped = False
    if cfg[r, FLOOR_AT_START] > 0.0 and arrival == 0.0:
        st[r, FLOOR] = ret
    if ret < st[r, FLOOR]:
        slot = -1  # floor_at_start: worse than the first rollout, discarded
    elif kept < n_best:
        slot = kept
        kept += 1
        st[r, KEPT] = kept
    elif all_capped:
        slot = 0
        for i in range(1, kept):
            if mem_arrival[r, i] < mem_arrival[r, slot]:
                slot = i
    else:
        # The worst kept and, among tied worst, the oldest (the heap root of Power).
        worst = 0
        for i in range(1, kept):
            if mem_ret[r, i] < mem_ret[r, worst] or (
                mem_ret[r, i] == mem_ret[r, worst] and mem_arrival[r, i] < mem_arrival[r, worst]
            ):
                worst = i
        if ret >= mem_ret[r, worst]:
            slot = worst
    if slot >= 0:
        mem_ret[r, slot] = ret
        mem_arrival[r, slot] = arrival + (0.5 if cap_ties and not terminated else 0.0)
        for k in range(n):
            mem_theta[r, slot, k] = theta[k]
    # return_weights, then u / u.sum()
    hi = mem_ret[r, 0]
    lo = mem_ret[r, 0]
    for i in range(1, kept):
        hi = max(hi, mem_ret[r, i])
        lo = min(lo, mem_ret[r, i])
    spread = hi - lo
    if spread <= 1e-12 * max(1.0, abs(hi)):
        for i in range(kept):
            u[i] = 1.0
    elif cfg[r, TRANSFORM] == 0.0:
        beta = cfg[r, BETA]
        for i in range(kept):
            u[i] = np.exp(beta * (mem_ret[r, i] - hi) / spread)
    else:
        for i in range(kept):
            u[i] = (mem_ret[r, i] - lo) / spread + 1e-6
    total = 0.0
    for i in range(kept):
        total += u[i]
    for i in range(kept):
        u[i] = u[i] / total
    adapt = cfg[r, ADAPT] > 0.0 and kept >= n_best
    decay = cfg[r, SIGMA_DECAY]
    floor = cfg[r, SIGMA_MIN]
    success = 1.0  # success_rule: exp(+-step) after every rollout but the first
    if cfg[r, SUCCESS_RULE] > 0.0 and arrival > 0.0:
        success = math.exp(SUCCESS_UP if slot >= 0 else -SUCCESS_DOWN)
    for k in range(n):
        old = mean[r, k]
        m = 0.0
        for i in range(kept):
            m += u[i] * mem_theta[r, i, k]
        mean[r, k] = m
        s = sigma[r, k] * decay
        if adapt:
            v = 0.0
            for i in range(kept):
                d = mem_theta[r, i, k] - old
                v += u[i] * (d * d)
            s = min(s, math.sqrt(v))
        if success != 1.0:
            s = min(s * success, cfg[r, SIGMA0])
        sigma[r, k] = max(s, floor)


@njit(cache=True, error_model="numpy")
def _cem_tell(r, theta, ret, cfg, mean, sigma, mem_theta, mem_ret, mem_arrival, st, order):  # noqa: ANN001
    n = mean.shape[1]
    pop = int(cfg[r, POPULATION])
    b = int(st[r, KEPT])
    mem_ret[r, b] = ret
    mem_arrival[r, b] = st[r, ARRIVALS]
    st[r, ARRIVALS] += 1.0
    for k in range(n):
        mem_theta[r, b, k] = theta[k]
    b += 1
    st[r, KEPT] = b
    if b < pop:
        return
    # Stable sort by descending return (insertion sort: ties keep sampling order).
    for i in range(pop):
        order[i] = i
    for i in range(1, pop):
        j = i
        while j > 0 and mem_ret[r, order[j - 1]] < mem_ret[r, order[j]]:
            order[j - 1], order[j] = order[j], order[j - 1]
            j -= 1
    n_elite = int(cfg[r, N_ELITE])
    kk = cfg[r, SMOOTHING]
    floor = cfg[r, SIGMA_MIN]
    for k in range(n):
        # numpy's elite.mean(axis=0) and elite.std(axis=0): rows summed in order, / n_elite.
        acc = 0.0
        for i in range(n_elite):
            acc += mem_theta[r, order[i], k]
        mu = acc / n_elite
        acc = 0.0
        for i in range(n_elite):
            d = mem_theta[r, order[i], k] - mu
            acc += d * d
        sd = math.sqrt(acc / n_elite)
        mean[r, k] = kk * mu + (1 - kk) * mean[r, k]
        sigma[r, k] = kk * (sd + floor) + (1 - kk) * sigma[r, k]
    st[r, KEPT] = 0.0


@njit(cache=True, error_model="numpy")
def tell(r, theta, ret, terminated, cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist,
         work):  # noqa: ANN001
    """Report run r's rollout of ``theta``: the search update, then the restart test.

    ``work`` is scratch of at least the memory size (weights, or CEM's sort order).
    Returns True when the run restarted.
    """
    if cfg[r, METHOD] == POWER:
        _power_tell(r, theta, ret, terminated, cfg, mean, sigma, mem_theta, mem_ret, mem_arrival, st, work)
    else:
        order = np.empty(work.shape[0], dtype=np.int64)
        _cem_tell(r, theta, ret, cfg, mean, sigma, mem_theta, mem_ret, mem_arrival, st, order)
    if ret > st[r, BEST]:
        st[r, BEST] = ret
        st[r, BEST_FAILED] = 1.0 if terminated else 0.0
    st[r, WORST] = min(st[r, WORST], ret)
    patience = int(cfg[r, PATIENCE])
    size = hist.shape[1]
    h = int(st[r, HIST_LEN])
    hist[r, h % size] = st[r, BEST]
    h += 1
    st[r, HIST_LEN] = h
    if patience <= 0 or h <= patience or st[r, BEST_FAILED] == 0.0:
        return False
    # history[-1 - patience]: patience + 1 entries back, the oldest in the ring.
    gain = st[r, BEST] - hist[r, (h - 1 - patience) % size]
    if gain <= cfg[r, TOL] * (st[r, BEST] - st[r, WORST]):
        st[r, RESTARTS] += 1.0
        start(r, cfg, theta0, mean, sigma, st, hist)
        return True
    return False


class SearchState:
    """The arrays of R runs' searches (rows as in the module docstring), all started."""

    def __init__(self, cfg: np.ndarray, theta0: np.ndarray) -> None:
        self.cfg = np.ascontiguousarray(np.atleast_2d(cfg), dtype=np.float64)
        self.theta0 = np.ascontiguousarray(np.atleast_2d(theta0), dtype=np.float64)
        runs, n = self.theta0.shape
        m = memory_size(self.cfg)
        self.mean = np.zeros((runs, n))
        self.sigma = np.zeros((runs, n))
        self.mem_theta = np.zeros((runs, m, n))
        self.mem_ret = np.zeros((runs, m))
        self.mem_arrival = np.zeros((runs, m))
        self.st = np.zeros((runs, len(ST_FIELDS)))
        self.hist = np.zeros((runs, int(max(1, self.cfg[:, PATIENCE].max())) + 1))
        self.work = np.zeros(m)
        for r in range(runs):
            start(r, self.cfg, self.theta0, self.mean, self.sigma, self.st, self.hist)

    def tell(self, r: int, theta: np.ndarray, ret: float, terminated: bool) -> bool:
        """`tell` for run r (tests and one-offs)."""
        return bool(tell(r, np.ascontiguousarray(theta, dtype=np.float64), float(ret), bool(terminated),
                         self.cfg, self.theta0, self.mean, self.sigma, self.mem_theta, self.mem_ret,
                         self.mem_arrival, self.st, self.hist, self.work))

    def ask(self, r: int, noise: np.ndarray) -> np.ndarray:
        """`ask` for run r."""
        out = np.empty(self.mean.shape[1])
        ask(r, self.mean, self.sigma, np.ascontiguousarray(noise, dtype=np.float64), out)
        return out
