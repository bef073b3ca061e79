"""Many cart-pole training runs multiplexed onto lanes: episodes and search updates compiled.

`run_training_batch` gives the same [`RunResult`][soaprl.rl.training.RunResult] list as
calling `run_training` once per run index, but the runs advance
together in one numba loop: each of the `LANES` lanes holds one run's current
episode (its exploration rollout, or the evaluation of its mean policy), and when a lane's
episode ends the run's search is told (compiled PoWER/CEM with restarts,
`soaprl.rl.compiled_search`) and its next episode starts in the same lane; a finished
run hands its lane to the next pending run. Python is entered only to draw exploration noise.

Seeds. Run i draws from ``default_rng(SeedSequence(seed, spawn_key=(i,)))`` exactly as the
per-run path: one ``standard_normal(n)`` per exploration episode, in order, drawn here in
blocks of `NOISE_BLOCK` episodes (a block is the same stream as that many single
draws; tested). Evaluations and restarts draw nothing, as in the per-run path.

Agreement with the per-run path. Episodes: lanes equal the single-episode kernel in steps and
failure flags, returns to about 1e-13 relative (`lanes`). Search: the compiled updates
follow the Python rules; PoWER's mean is summed in another order than ``u @ thetas`` (round-
off). So a run's curve equals the per-run curve until, rarely, a chaotic episode's length
flips on a last-bit difference; from there the run's numbers differ (as they do between the
per-run path's own two kernels: 1 of 30 runs in a 1000-episode check, docs/rl.md).

Engines. ``engine="lanes"`` (default where supported and the start-up check of
`soaprl.rl.simd` passes) or ``"scalar"``: the same compiled search loop with each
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
    linear_mode,
    load_lane,
    new_buffers,
    new_scratch,
    patch_and_commit,
    run_steps,
    shared_reward,
)

__all__ = ["NOISE_BLOCK", "run_training_batch", "run_training_pairs"]

# numba caches these kernels by this file only: a change to compiled_search (engine 3: the cap
# tie rule; PoWER's floor_at_start, its success_rule) reaches them once this file changes too or the
# cache is cleared.

#: Exploration episodes of noise drawn per run at a time. Noise is held per lane, not per run
#: (a run stays in its lane until it ends): LANES x block x 256 x 8 B = 1.6 MB.
NOISE_BLOCK = 100

# Job codes of a run's next episode.
_EXPLORE = 0
_EVAL = 1
_NEED_NOISE = 2
_FINISHED = 3


@njit(cache=True, error_model="numpy")
def _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, slot, mean, sigma, cur):  # noqa: ANN001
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
    cs.ask(r, mean, sigma, noise[slot[r], row], cur[r])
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
                     n_eval, ros, noise, noise_start, slot, out_steps, out_ret, out_esteps, out_eret, cur,
                     search, grid, bufs, need):  # noqa: ANN001
    # Advance every run on the lanes until all are finished (returns 0) or some run needs a
    # noise block (returns 1; need[0] = that run). State lives in the arrays, so a call
    # resumes exactly where the previous one returned.
    cfg, theta0, mean, sigma, mem_theta, mem_ret, mem_arrival, st, hist, work = search
    c0, iw, hs, qs, dims, centers, counts, steps = grid
    S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV = bufs
    g, a, b, spn = new_scratch(centers.shape[1])
    n_runs = s0.shape[0]
    L = lane_run.shape[0]
    WS = np.zeros(w.shape[1])
    shared = shared_reward(w, linear, WS)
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
                    slot[r] = ln
                job = _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, slot, mean,
                                sigma, cur)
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
        code, _ = run_steps(S, SN, P, TH, W, WS, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV, c0, iw, hs, qs,
                            dims, linear_mode(LIN, ACT, shared))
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
                      noise_start, slot, out_steps, out_ret, out_esteps, out_eret, cur, search, pgrid, rgrid,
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
            job = _next_job(r, prog, eval_at, n_eval, episodes, ros, noise, noise_start, slot, mean, sigma,
                            cur)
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
    """The per-run inputs of one batch (row r = the r-th requested run)."""

    pairs: list[tuple[TrainConfig, int]]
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


def _prepare(pairs: list[tuple[TrainConfig, int]], rollouts: dict) -> _Runs:  # noqa: ANN001
    runs = len(pairs)
    points = [evaluation_points(c.episodes, c.eval_every) for c, _ in pairs]
    k = max(len(p) for p in points)
    rows, theta0, s0, params, w, linear, caps = [], [], [], [], [], [], []
    for config, _ in pairs:
        rollout = rollouts[config.config_hash()]
        n = rollout.n_params
        rows.append(cs.config_row(config.method, config.run_search_options, config.restart_patience,
                                  config.restart_tol))
        theta0.append(initial_theta(config, n))
        s0.append(rollout.init_state)
        params.append(rollout._params)
        w.append(rollout._w if rollout._w.shape[0] == n else np.zeros(n))
        linear.append(rollout._kind == 1)
        caps.append(rollout.max_steps)
    eval_at = np.full((runs, k), -1, dtype=np.int64)
    for r, p in enumerate(points):
        eval_at[r, : len(p)] = p
    return _Runs(
        pairs=pairs,
        s0=np.array(s0),
        params=np.array(params),
        w=np.array(w),
        linear=np.array(linear, dtype=np.bool_),
        max_steps=np.array(caps, dtype=np.int64),
        episodes=np.array([c.episodes for c, _ in pairs], dtype=np.int64),
        eval_at=eval_at,
        n_eval=np.array([len(p) for p in points], dtype=np.int64),
        ros=np.array([1 if c.start_rolled_out else 0 for c, _ in pairs], dtype=np.int64),
        rngs=[np.random.default_rng(np.random.SeedSequence(c.seed, spawn_key=(i,))) for c, i in pairs],
        search=cs.SearchState(np.array(rows), np.array(theta0)),
    )


def choose_engine(rollout) -> str:  # noqa: ANN001
    """``lanes`` when the rollout runs on lanes and the start-up check passes, else ``scalar``."""
    if not lanes_support(rollout):
        return "scalar"
    from soaprl.tasks.cartpole.selftest import lanes_choice

    return "lanes" if lanes_choice().vectorized else "scalar"


def run_training_batch(config: TrainConfig, run_indices, *, engine: str | None = None) -> list[RunResult]:  # noqa: ANN001
    """Runs ``run_indices`` of ``config``, multiplexed; equal to ``[run_training(config, i) ...]``.

    Up to the round-off described in the module docstring. ``engine``: ``lanes``, ``scalar``
    or None (choose: `choose_engine`).
    """
    return run_training_pairs([(config, int(i)) for i in run_indices], engine=engine)


def run_training_pairs(pairs, *, engine: str | None = None) -> list[RunResult]:  # noqa: ANN001
    """Runs of several configs at once: ``pairs`` of (TrainConfig, run index), results in order.

    Every run that can go on the lanes shares one lane batch whatever its config (scenario,
    reward, search, budget), so lanes stay busy until the last runs; the others run on the
    scalar engine, config by config. ``wall_time`` of each result is its batch's wall time
    divided evenly over the batch's runs.
    """
    pairs = [(c, int(i)) for c, i in pairs]
    if any(i < 0 for _, i in pairs):
        raise SoaprlError("run indices must be >= 0")
    if engine not in (None, "lanes", "scalar"):
        raise SoaprlError(f"unknown engine {engine!r}; choose lanes or scalar")
    rollouts: dict[str, object] = {}
    for config, _ in pairs:
        if config.engine != "linear":
            raise SoaprlError(f"the batch path runs the linear engine, not {config.engine}")
        key = config.config_hash()
        if key not in rollouts:
            rollouts[key] = make_rollout(config)
    groups: dict[tuple, list[int]] = {}
    for j, (config, _) in enumerate(pairs):
        rollout = rollouts[config.config_hash()]
        use = engine or choose_engine(rollout)
        if use == "lanes" and not lanes_support(rollout):
            raise SoaprlError("this rollout (policy or reward grid) does not run on lanes; "
                              "use engine='scalar'")
        # Lanes share one policy grid, and learned-reward runs go apart from baseline ones: a
        # batch with any learned reward computes w . f on every lane (3.2x vs 2.0x the
        # single-episode kernel, measured). The scalar engine runs one config at a time.
        # Rewards are not split further: a batch whose learned-reward runs all share one
        # reward runs its reward pass on a shared weight vector (lanes.linear_mode 2), but
        # splitting a sweep's batch by reward (its runs cycle through the teacher seeds'
        # rewards) left groups of one or two runs on eight lanes (measured: far slower).
        if use == "lanes":
            key: tuple = ("lanes", (rollout.policy_spec, rollout._kind))
        else:
            key = ("scalar", config.config_hash())
        groups.setdefault(key, []).append(j)
    results: list[RunResult | None] = [None] * len(pairs)
    for (kind, what), members in groups.items():
        sub = [pairs[j] for j in members]
        out = _run_group(sub, rollouts, None if kind == "lanes" else rollouts[what])
        for j, res in zip(members, out, strict=True):
            results[j] = res
    return results  # type: ignore[return-value]


def _run_group(pairs: list[tuple[TrainConfig, int]], rollouts: dict,
               scalar_rollout) -> list[RunResult]:  # noqa: ANN001
    # One compiled batch: all on the lanes (scalar_rollout None), or all of one config on
    # the scalar engine (scalar_rollout: that config's rollout).
    start = time.perf_counter()
    d = _prepare(pairs, rollouts)
    runs, n = d.search.mean.shape
    e_max = int(d.episodes.max())
    block = min(NOISE_BLOCK, e_max)
    noise = np.zeros((LANES if scalar_rollout is None else 1, block, n))
    noise_start = np.full(runs, -(10**9), dtype=np.int64)
    slot = np.zeros(runs, dtype=np.int64)  # the noise row block of run r: its lane (scalar: 0)
    prog = np.zeros((runs, 2), dtype=np.int64)
    out_steps = np.zeros((runs, e_max), dtype=np.int64)
    out_ret = np.zeros((runs, e_max))
    k = d.eval_at.shape[1]
    out_esteps = np.zeros((runs, k), dtype=np.int64)
    out_eret = np.zeros((runs, k))
    cur = np.zeros((runs, n))
    s = d.search
    search = (s.cfg, s.theta0, s.mean, s.sigma, s.mem_theta, s.mem_ret, s.mem_arrival, s.st, s.hist, s.work)
    next_run = np.zeros(1, dtype=np.int64)
    need = np.zeros(1, dtype=np.int64)
    if scalar_rollout is None:
        rollout = rollouts[pairs[0][0].config_hash()]
        dims, centers, counts, iw, steps = rollout._p
        grid = (np.ascontiguousarray(centers[:, 0]), iw, np.ascontiguousarray(steps[:, 0]),
                np.ascontiguousarray(steps[:, 1]), dims, centers, counts, steps)
        bufs = new_buffers()
        lane_run = np.full(LANES, -1, dtype=np.int64)
        lane_job = np.zeros(LANES, dtype=np.int64)

        def call() -> int:
            return _multiplex_lanes(lane_run, lane_job, next_run, prog, d.s0, d.params, d.w, d.linear,
                                    d.max_steps, d.episodes, d.eval_at, d.n_eval, d.ros, noise, noise_start,
                                    slot, out_steps, out_ret, out_esteps, out_eret, cur, search, grid, bufs,
                                    need)
    else:
        rollout = scalar_rollout
        r_normalized = rollout.reward.spec.normalized if rollout.reward is not None else True
        w_full = np.tile(rollout._w, (runs, 1))

        def call() -> int:
            return _multiplex_scalar(next_run, prog, d.s0, d.params, w_full, rollout._kind, d.max_steps,
                                     d.episodes, d.eval_at, d.n_eval, d.ros, noise, noise_start, slot,
                                     out_steps, out_ret, out_esteps, out_eret, cur, search, rollout._p,
                                     rollout._r, rollout.specialized, r_normalized, rollout._shared, need)

    while call() == 1:
        r = int(need[0])
        first = int(prog[r, 0] - d.ros[r])  # index of the run's next draw
        rows = min(block, int(d.episodes[r] - d.ros[r]) - first)
        # One block = `rows` consecutive standard_normal(n) draws of this run's generator.
        noise[slot[r], :rows] = d.rngs[r].standard_normal((rows, n))
        noise_start[r] = first
    wall = (time.perf_counter() - start) / runs
    results = []
    for r, (config, i) in enumerate(pairs):
        e, kr = int(d.episodes[r]), int(d.n_eval[r])
        # The search is shift-invariant; an absorbing end's constant joins the reported returns.
        offset = rollouts[config.config_hash()].return_offset
        results.append(RunResult(
            run_index=i,
            key=config.run_key(i),
            steps=out_steps[r, :e].copy(),
            returns=out_ret[r, :e] + offset,
            env_returns=out_steps[r, :e].astype(np.float64),  # +1 per step: the env's return is the length
            eval_episodes=d.eval_at[r, :kr].copy(),
            eval_steps=out_esteps[r, :kr].copy(),
            eval_returns=out_eret[r, :kr] + offset,
            eval_env_returns=out_esteps[r, :kr].astype(np.float64),
            final_theta=s.mean[r].copy(),
            restarts=int(s.st[r, cs.RESTARTS]),
            wall_time=wall,
        ))
    return results
