"""Many cart-pole training runs multiplexed onto lanes: episodes and search updates compiled.

:func:`run_training_batch` gives the same :class:`~soaprl.rl.training.RunResult` list as
calling :func:`~soaprl.rl.training.run_training` once per run index, but the runs advance
together in one numba loop: each of the :data:`~.lanes.LANES` lanes holds one run's current
episode (its exploration rollout, or the evaluation of its mean policy), and when a lane's
episode ends the run's search is told (compiled PoWER/CEM with restarts,
:mod:`soaprl.rl.compiled_search`) and its next episode starts in the same lane; a finished
run hands its lane to the next pending run. Python is entered only to draw exploration noise.

Seeds. Run i draws from ``default_rng(SeedSequence(seed, spawn_key=(i,)))`` exactly as the
per-run path: one ``standard_normal(n)`` per exploration episode, in order, drawn here in
blocks of :data:`NOISE_BLOCK` episodes (a block is the same stream as that many single
draws; tested). Evaluations and restarts draw nothing, as in the per-run path.

Agreement with the per-run path. Episodes: lanes equal the single-episode kernel in steps and
failure flags, returns to about 1e-13 relative (:mod:`.lanes`). Search: the compiled updates
follow the Python rules; PoWER's mean is summed in another order than ``u @ thetas`` (round-
off). So a run's curve equals the per-run curve until, rarely, a chaotic episode's length
flips on a last-bit difference; from there the run's numbers differ (as they do between the
per-run path's own two kernels: 1 of 30 runs in a 1000-episode check, docs/rl.md).

Engines. ``engine="lanes"`` (default where supported and the start-up check of
:mod:`soaprl.rl.simd` passes) or ``"scalar"``: the same compiled search loop with each
episode run by the per-run path's own kernel (bit-identical episodes), for rollouts the
lanes do not support and for CPUs where the vector kernel does not pay.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError
from soaprl.rl import compiled_search as cs
from soaprl.rl.loop import evaluation_points
from soaprl.rl.training import RunResult, TrainConfig, initial_theta, make_rollout
from soaprl.tasks.cartpole.kernels import cartpole_episode, cartpole_episode_4x4
from soaprl.tasks.cartpole.lanes import (
    LANES,
    idle_lane,
    lanes_support,
    load_lane,
    new_buffers,
    new_scratch,
    patch_and_commit,
    run_steps,
)

__all__ = ["NOISE_BLOCK", "run_training_batch"]

#: Exploration episodes of noise drawn per run at a time (memory: runs x block x 256 x 8 B).
NOISE_BLOCK = 100

# Job codes of a run's next episode.
_EXPLORE = 0
_EVAL = 1
_NEED_NOISE = 2
_FINISHED = 3


@njit(cache=True, error_model="numpy")
def _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, mean, sigma, cur):  # noqa: ANN001
    # What run r does next (loop.run_policy_search's order: evaluate at each evaluation
    # point before that episode's rollout; with roll-out-start (ros[r] = 1) episode 0 rolls
    # out the mean and draws nothing); sets cur[r] to the theta to roll out.
    e = prog[r, 0]
    k = prog[r, 1]
    if k < n_eval[r] and eval_at[r, k] == e:
        for j in range(mean.shape[1]):
            cur[r, j] = mean[r, j]
        return _EVAL
    if e >= episodes[r]:
        return _FINISHED
    if e == 0 and ros[r] == 1:
        for j in range(mean.shape[1]):
            cur[r, j] = mean[r, j]
        return _EXPLORE
    row = e - ros[r] - noise_start[r]
    if row < 0 or row >= noise.shape[1]:
        return _NEED_NOISE
    cs.ask(r, mean, sigma, noise[r, row], cur[r])
    return _EXPLORE


@njit(cache=True, error_model="numpy")
def _finish_job(r, job, steps, ret, failed, prog, out_steps, out_ret, out_esteps, out_eret, cur, cfg, theta0,
                mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work):  # noqa: ANN001
    if job == _EVAL:
        k = prog[r, 1]
        out_esteps[r, k] = steps
        out_eret[r, k] = ret
        prog[r, 1] = k + 1
        return
    e = prog[r, 0]
    out_steps[r, e] = steps
    out_ret[r, e] = ret
    cs.tell(r, cur[r], ret, failed, cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work)
    prog[r, 0] = e + 1


@njit(cache=True, error_model="numpy")
def _multiplex_lanes(lane_run, lane_job, next_run, prog, s0, params, w, linear, max_steps, episodes, eval_at,
                     n_eval, ros, noise, noise_start, out_steps, out_ret, out_esteps, out_eret, cur, search,
                     grid, bufs, need):  # noqa: ANN001
    # Advance every run on the lanes until all are finished (returns 0) or some run needs a
    # noise block (returns 1; need[0] = that run). State lives in the arrays, so a call
    # resumes exactly where the previous one returned.
    cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work = search
    c0, iw, hs, qs, dims, centers, counts, steps = grid
    S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV = bufs
    g, a, b, spn = new_scratch(centers.shape[1])
    n_runs = s0.shape[0]
    L = lane_run.shape[0]
    any_linear = False
    for r in range(n_runs):
        any_linear = any_linear or linear[r]
    while True:
        # Give every lane without an episode one: its run's next job, or the next run.
        active = 0
        for ln in range(L):
            while ACT[ln] == 0.0:
                r = lane_run[ln]
                if r < 0:
                    if next_run[0] >= n_runs:
                        break
                    r = next_run[0]
                    next_run[0] += 1
                    lane_run[ln] = r
                job = _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, mean, sigma, cur)
                if job == _NEED_NOISE:
                    need[0] = r
                    return 1
                if job == _FINISHED:
                    lane_run[ln] = -1
                    idle_lane(ln, S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT)
                    continue
                lane_job[ln] = job
                load_lane(ln, s0[r], params[r], cur[r], w[r], linear[r], max_steps[r], S, P, TH, W, THR, WR,
                          RET, T, MAXT, LIN, ACT)
            if ACT[ln] > 0.0:
                active += 1
        if active == 0:
            return 0
        code, _ = run_steps(S, SN, P, TH, W, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV, c0, iw, hs, qs, dims,
                            any_linear)
        if code == 1 and not patch_and_commit(S, SN, P, THR, WR, INC, FL, RET, T, MAXT, LIN, ACT, EV, dims,
                                              centers, counts, iw, steps, g, a, b, spn):
            continue
        for ln in range(L):
            if EV[ln] == 0.0:
                continue
            r = lane_run[ln]
            _finish_job(r, lane_job[ln], int(T[ln]), RET[ln], FL[ln] > 0.0, prog, out_steps, out_ret,
                        out_esteps, out_eret, cur, cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival,
                        st, hist, work)
            ACT[ln] = 0.0


@njit(cache=True, error_model="numpy")
def _multiplex_scalar(next_run, prog, s0, params, w, kind, max_steps, episodes, eval_at, n_eval, ros, noise,
                      noise_start, out_steps, out_ret, out_esteps, out_eret, cur, search, pgrid, rgrid,
                      specialized, r_normalized, shared, need):  # noqa: ANN001
    # The same search loop, each episode by the per-run path's kernel, run after run.
    cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work = search
    p_dims, p_centers, p_counts, p_iw, p_steps = pgrid
    r_dims, r_centers, r_counts, r_iw, r_steps = rgrid
    no_record = np.empty((0, 4))
    n_runs = s0.shape[0]
    while next_run[0] < n_runs:
        r = next_run[0]
        while True:
            job = _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, mean, sigma, cur)
            if job == _NEED_NOISE:
                need[0] = r
                return 1
            if job == _FINISHED:
                break
            if specialized:
                n, ret, failed = cartpole_episode_4x4(
                    s0[r], params[r], cur[r], p_dims, p_centers, p_iw, p_steps, kind, w[r], r_dims, r_centers,
                    r_counts, r_iw, r_steps, r_normalized, shared, max_steps[r], no_record)
            else:
                n, ret, failed = cartpole_episode(
                    s0[r], params[r], cur[r], p_dims, p_centers, p_counts, p_iw, p_steps, True, kind, w[r],
                    r_dims, r_centers, r_counts, r_iw, r_steps, r_normalized, shared, max_steps[r], no_record)
            _finish_job(r, job, n, ret, failed, prog, out_steps, out_ret, out_esteps, out_eret, cur, cfg,
                        theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work)
        next_run[0] += 1
    return 0


@dataclass
class _Runs:
    """The per-run inputs and outputs of one batch (row r = the r-th requested run)."""

    indices: list[int]
    s0: np.ndarray
    params: np.ndarray
    w: np.ndarray
    linear: np.ndarray
    max_steps: np.ndarray
    episodes: np.ndarray
    eval_at: np.ndarray
    n_eval: np.ndarray
    ros: np.ndarray
    rngs: list[np.random.Generator]
    search: cs.SearchState


def _prepare(config: TrainConfig, run_indices: list[int]):  # noqa: ANN202
    if config.engine != "linear":
        raise SoaprlError(f"run_training_batch runs the linear engine, not {config.engine}")
    rollout = make_rollout(config)
    n = rollout.n_params
    runs = len(run_indices)
    points = evaluation_points(config.episodes, config.eval_every)
    row = cs.config_row(config.method, config.search_options, config.restart_patience, config.restart_tol)
    theta0 = initial_theta(config, n)
    data = _Runs(
        indices=list(run_indices),
        s0=np.tile(rollout.init_state, (runs, 1)),
        params=np.tile(rollout._params, (runs, 1)),
        w=np.tile(rollout._w if rollout._w.shape[0] == n else np.zeros(n), (runs, 1)),
        linear=np.full(runs, rollout._kind == 1),
        max_steps=np.full(runs, rollout.max_steps, dtype=np.int64),
        episodes=np.full(runs, config.episodes, dtype=np.int64),
        eval_at=np.tile(np.asarray(points, dtype=np.int64), (runs, 1)),
        n_eval=np.full(runs, len(points), dtype=np.int64),
        ros=np.full(runs, 1 if config.start_rolled_out else 0, dtype=np.int64),
        rngs=[np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(i,)))
              for i in run_indices],
        search=cs.SearchState(np.tile(row, (runs, 1)), np.tile(theta0, (runs, 1))),
    )
    return rollout, data


def choose_engine(rollout) -> str:  # noqa: ANN001
    """``lanes`` when the rollout runs on lanes and the start-up check passes, else ``scalar``."""
    if not lanes_support(rollout):
        return "scalar"
    from soaprl.tasks.cartpole.selftest import lanes_choice

    return "lanes" if lanes_choice().vectorized else "scalar"


def run_training_batch(config: TrainConfig, run_indices, *, engine: str | None = None) -> list[RunResult]:  # noqa: ANN001
    """Runs ``run_indices`` of ``config``, multiplexed; equal to ``[run_training(config, i) ...]``.

    Up to the round-off described in the module docstring. ``engine``: ``lanes``, ``scalar``
    or None (choose: :func:`choose_engine`). ``wall_time`` of each result is the batch's
    wall time divided evenly over its runs.
    """
    indices = [int(i) for i in run_indices]
    if any(i < 0 for i in indices):
        raise SoaprlError("run indices must be >= 0")
    if not indices:
        return []
    start = time.perf_counter()
    rollout, d = _prepare(config, indices)
    engine = engine or choose_engine(rollout)
    if engine not in ("lanes", "scalar"):
        raise SoaprlError(f"unknown engine {engine!r}; choose lanes or scalar")
    if engine == "lanes" and not lanes_support(rollout):
        raise SoaprlError("this rollout (policy or reward grid) does not run on lanes; use engine='scalar'")
    runs, n = d.s0.shape[0], rollout.n_params
    block = min(NOISE_BLOCK, config.episodes)
    noise = np.zeros((runs, block, n))
    noise_start = np.full(runs, -(10**9), dtype=np.int64)
    prog = np.zeros((runs, 2), dtype=np.int64)
    out_steps = np.zeros((runs, config.episodes), dtype=np.int64)
    out_ret = np.zeros((runs, config.episodes))
    k = d.eval_at.shape[1]
    out_esteps = np.zeros((runs, k), dtype=np.int64)
    out_eret = np.zeros((runs, k))
    cur = np.zeros((runs, n))
    s = d.search
    search = (s.cfg, s.theta0, s.mean, s.sigma, s.mem_theta, s.mem_ret, s.mem_arrival, s.st, s.hist, s.work)
    next_run = np.zeros(1, dtype=np.int64)
    need = np.zeros(1, dtype=np.int64)
    if engine == "lanes":
        dims, centers, counts, iw, steps = rollout._p
        grid = (np.ascontiguousarray(centers[:, 0]), iw, np.ascontiguousarray(steps[:, 0]),
                np.ascontiguousarray(steps[:, 1]), dims, centers, counts, steps)
        bufs = new_buffers()
        lane_run = np.full(LANES, -1, dtype=np.int64)
        lane_job = np.zeros(LANES, dtype=np.int64)

        def call() -> int:
            return _multiplex_lanes(lane_run, lane_job, next_run, prog, d.s0, d.params, d.w, d.linear,
                                    d.max_steps, d.episodes, d.eval_at, d.n_eval, d.ros, noise, noise_start,
                                    out_steps,
                                    out_ret, out_esteps, out_eret, cur, search, grid, bufs, need)
    else:
        r_normalized = rollout.reward.spec.normalized if rollout.reward is not None else True
        w_full = np.tile(rollout._w, (runs, 1))

        def call() -> int:
            return _multiplex_scalar(next_run, prog, d.s0, d.params, w_full, rollout._kind, d.max_steps,
                                     d.episodes, d.eval_at, d.n_eval, d.ros, noise, noise_start, out_steps,
                                     out_ret, out_esteps, out_eret, cur, search, rollout._p, rollout._r,
                                     rollout.specialized, r_normalized, rollout._shared, need)

    while call() == 1:
        r = int(need[0])
        first = int(prog[r, 0] - d.ros[r])  # index of the run's next draw
        rows = min(block, config.episodes - int(d.ros[r]) - first)
        # One block = `rows` consecutive standard_normal(n) draws of this run's generator.
        noise[r, :rows] = d.rngs[r].standard_normal((rows, n))
        noise_start[r] = first
    wall = (time.perf_counter() - start) / runs
    results = []
    for r, i in enumerate(indices):
        results.append(RunResult(
            run_index=i,
            key=config.run_key(i),
            steps=out_steps[r].copy(),
            returns=out_ret[r].copy(),
            env_returns=out_steps[r].astype(np.float64),  # +1 per step: the env's return is the length
            eval_episodes=d.eval_at[r].copy(),
            eval_steps=out_esteps[r].copy(),
            eval_returns=out_eret[r].copy(),
            eval_env_returns=out_esteps[r].astype(np.float64),
            final_theta=s.mean[r].copy(),
            restarts=int(s.st[r, cs.RESTARTS]),
            wall_time=wall,
        ))
    return results
