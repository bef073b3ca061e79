"""Lane-batched cart-pole episodes: L independent episodes in lockstep, one per SIMD lane.

The single-episode kernel (`kernels`) is latency-bound: each step is one serial chain
of exps, sums, divisions and physics, and the CPU waits on it. Here L = `LANES`
episodes (each with its own policy, start state, physical parameters, reward and step cap)
advance together, every value a `soaprl.rl.simd` vector with one episode per lane, so
the chains of different episodes overlap. A lane whose episode ends is refilled with the
next pending one at once (waiting for the whole batch instead wasted about half the work on
the long tail of episode lengths, measured on the Xeon this was designed on).

What a lane computes is the scalar kernel's step, with three differences in the last bits:
exp, sin and cos are the polynomials of `soaprl.rl.lane_math` (within 1 ulp of libm);
the first Gaussian of each dimension is divided out of the normalized grid row (it cancels
in f = outer(rows) / product(row sums)), so a row costs one exp instead of two; and the
sums follow the general kernel's order (strict IEEE, no fused multiply-adds in the policy's;
the learned reward's are fused, which moves returns only), not the 4x4 kernel's reassociated
one. A lane whose state leaves the polynomials' ranges (a grid row
more than 20 widths from its first center, where the exact kernel may take its far-outside
fallback, or |theta| > 0.78, or NaN) is recomputed for that step by the exact scalar code of
`cartpole_episode` (libm, the grid's own fallback), so
no lane ever depends on the polynomials outside their ranges. Tests compare every lane with
the single-episode kernel: same steps and failure flags, returns within round-off.

Supported: the cart-pole policy grid (4 dims x 4 evenly spaced centers, normalized) with the
baseline reward or a linear reward on the same grid; `lanes_support` says whether a
rollout qualifies. Layout: each per-lane quantity is a row of L consecutive float64 in a
flat array (state row j at ``S[j * L : (j + 1) * L]``, weight k at ``TH[k * L : ...]``).

Where the time goes (one core of the Zen 3 EPYC, `component_seconds`): per 8-lane
step, features 0.13 us, policy and reward products 0.21 us with a shared reward (0.28 us with
per-lane reward weights), physics 0.04 us. The products are bound by reading the weights:
a lane's 256 policy weights (and its reward's) are read every step, so a reward shared by
every lane is broadcast from 2 KB instead (`linear_mode`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from soaprl.rl.grid_kernels import bilinear, grid_factors, grid_outer
from soaprl.rl.lane_math import EXP_RANGE, SINCOS_RANGE, vexp, vsincos
from soaprl.rl.simd import WIDTH, any_lane, fma, lane, load, no_lanes, not_le, select, splat, store
from soaprl.tasks.cartpole.physics import cartpole_step

__all__ = ["LANES", "lane_episodes", "lanes_support"]

#: Episodes stepped together (one per vector lane).
LANES = WIDTH
L = LANES
#: A grid row is computed exactly (libm) once its first center is this many widths away.
ROW_REACH = 20.0
_N = 256  # the grid's features: 4 x 4 x 4 x 4


def lanes_support(rollout) -> bool:  # noqa: ANN001
    """True when a `CartPoleRollout` can run on lanes.

    Its policy grid must be the cart-pole's own (the 4x4 kernel's case) and its reward the
    baseline or linear on that same grid.
    """
    return bool(rollout.specialized and rollout._shared)


@njit(cache=True, error_model="numpy", inline="always")
def _exact_lane_step(ln, S, P, THR, WR, LIN, dims, centers, counts, inv_widths, steps, g, a, b, spn):  # noqa: ANN001
    # One step of lane ln with the general kernel's exact scalar code; returns (increment of
    # the return, failed) and leaves the new state in spn[12:16] (spn: state, params, next).
    s = spn[0:4]
    p = spn[4:12]
    nxt = spn[12:16]
    for j in range(4):
        s[j] = S[j * L + ln]
    for j in range(8):
        p[j] = P[j * L + ln]
    norm = grid_factors(s, dims, centers, counts, inv_widths, steps, True, g)
    n_a, n_b = grid_outer(g, counts, a, b)
    act = bilinear(THR[ln], a, n_a, b, n_b) / norm
    if act > 1.0:
        act = 1.0
    elif act < -1.0:
        act = -1.0
    inc = bilinear(WR[ln], a, n_a, b, n_b) / norm if LIN[ln] > 0.0 else 1.0
    failed = cartpole_step(s, act, p, nxt)
    return inc, failed


@njit(cache=True, error_model="numpy", inline="always")
def _features(S, C, AB, c0, iw, hs, qs, dims):  # noqa: ANN001
    # The grid's rows and their outer products a = AB[0:16], b = AB[16:32]; returns (the
    # normalizer, the mask of lanes whose rows leave the polynomials' ranges).
    bad = no_lanes()
    norm = splat(1.0)
    for i in range(4):
        s = load(S, dims[i] * L)
        z = (s - c0[i]) * iw[i]
        bad = bad | not_le(z * z, ROW_REACH * ROW_REACH)
        h = hs[i]
        arg = h * z - 0.5 * h * h
        arg = select(arg > EXP_RANGE, EXP_RANGE, arg)
        arg = select(arg < -EXP_RANGE, -EXP_RANGE, arg)
        # Row (1, r, r^2 q, r^3 q^3) = the scalar kernel's row divided by its first Gaussian.
        r = vexp(arg)
        g1 = r
        r = r * qs[i]
        g2 = g1 * r
        r = r * qs[i]
        g3 = g2 * r
        store(C, (4 * i + 1) * L, g1)
        store(C, (4 * i + 2) * L, g2)
        store(C, (4 * i + 3) * L, g3)
        norm = norm * (((1.0 + g1) + g2) + g3)
    # Outer products of rows (0, 1) into a = AB[0:16] and of rows (2, 3) into b = AB[16:32].
    for half in range(2):
        lo = 8 * half
        for i in range(4):
            gi = splat(1.0) if i == 0 else load(C, (lo + i) * L)
            store(AB, (16 * half + 4 * i) * L, gi)
            for j in range(1, 4):
                store(AB, (16 * half + 4 * i + j) * L, gi * load(C, (lo + 4 + j) * L))
    return norm, bad


@njit(cache=True, error_model="numpy", inline="always")
def _products(TH, W, WS, AB, C, any_linear):  # noqa: ANN001
    # (theta . f, w . f) times the normalizer (see _lane_step for any_linear).
    # theta . f and w . f as bilinear forms, two rows of the 16 x 16 matrices at a time (the
    # accumulators stay in registers), summed in the general kernel's order.
    tt = splat(0.0)
    wt = splat(0.0)
    for p in range(0, 16, 4):
        if any_linear == 0:
            # Policy only: four rows at a time, so each b_q is loaded once per four rows.
            r0 = p * 16
            c_0 = splat(0.0)
            c_1 = splat(0.0)
            c_2 = splat(0.0)
            c_3 = splat(0.0)
            for q in range(16):
                bq = load(AB, (16 + q) * L)
                c_0 = c_0 + load(TH, (r0 + q) * L) * bq
                c_1 = c_1 + load(TH, (r0 + 16 + q) * L) * bq
                c_2 = c_2 + load(TH, (r0 + 32 + q) * L) * bq
                c_3 = c_3 + load(TH, (r0 + 48 + q) * L) * bq
            tt = tt + (load(AB, p * L) * c_0 + load(AB, (p + 1) * L) * c_1 + load(AB, (p + 2) * L) * c_2
                       + load(AB, (p + 3) * L) * c_3)
            continue
        for pair in range(2):
            r0 = (p + 2 * pair) * 16
            c_0 = splat(0.0)
            c_1 = splat(0.0)
            d_0 = splat(0.0)
            d_1 = splat(0.0)
            if any_linear == 2:
                for q in range(16):
                    bq = load(AB, (16 + q) * L)
                    c_0 = c_0 + load(TH, (r0 + q) * L) * bq
                    c_1 = c_1 + load(TH, (r0 + 16 + q) * L) * bq
                    d_0 = fma(bq, WS[r0 + q], d_0)
                    d_1 = fma(bq, WS[r0 + 16 + q], d_1)
            else:
                for q in range(16):
                    bq = load(AB, (16 + q) * L)
                    c_0 = c_0 + load(TH, (r0 + q) * L) * bq
                    c_1 = c_1 + load(TH, (r0 + 16 + q) * L) * bq
                    d_0 = fma(load(W, (r0 + q) * L), bq, d_0)
                    d_1 = fma(load(W, (r0 + 16 + q) * L), bq, d_1)
            store(C, (16 + 4 * pair) * L, c_0)
            store(C, (17 + 4 * pair) * L, c_1)
            store(C, (18 + 4 * pair) * L, d_0)
            store(C, (19 + 4 * pair) * L, d_1)
        a0 = load(AB, p * L)
        a1 = load(AB, (p + 1) * L)
        a2 = load(AB, (p + 2) * L)
        a3 = load(AB, (p + 3) * L)
        tt = tt + (a0 * load(C, 16 * L) + a1 * load(C, 17 * L) + a2 * load(C, 20 * L) + a3 * load(C, 21 * L))
        wt = wt + (a0 * load(C, 18 * L) + a1 * load(C, 19 * L) + a2 * load(C, 22 * L) + a3 * load(C, 23 * L))
    return tt, wt


@njit(cache=True, error_model="numpy", inline="always")
def _physics(S, SN, P, FL, act):  # noqa: ANN001
    # cartpole_step on every lane: the new state into SN, failure (1.0/0.0) into FL; returns
    # the mask of lanes whose angle leaves vsincos's range.
    # Operation for operation as the scalar function.
    gravity = load(P, 0)
    masscart = load(P, L)
    masspole = load(P, 2 * L)
    length = load(P, 3 * L)
    force = load(P, 4 * L) * act
    tau = load(P, 5 * L)
    x_thr = load(P, 6 * L)
    th_thr = load(P, 7 * L)
    total_mass = masspole + masscart
    polemass_length = masspole * length
    x = load(S, 0)
    x_dot = load(S, L)
    theta = load(S, 2 * L)
    theta_dot = load(S, 3 * L)
    bad = not_le(theta * theta, SINCOS_RANGE * SINCOS_RANGE)
    sintheta, costheta = vsincos(theta)
    temp = (force + polemass_length * theta_dot * theta_dot * sintheta) / total_mass
    thetaacc = (gravity * sintheta - costheta * temp) / (
        length * (4.0 / 3.0 - masspole * costheta * costheta / total_mass)
    )
    xacc = temp - polemass_length * thetaacc * costheta / total_mass
    nx = x + tau * x_dot
    nth = theta + tau * theta_dot
    store(SN, 0, nx)
    store(SN, L, x_dot + tau * xacc)
    store(SN, 2 * L, nth)
    store(SN, 3 * L, theta_dot + tau * thetaacc)
    failed = (nx < -x_thr) | (nx > x_thr) | (nth < -th_thr) | (nth > th_thr)
    store(FL, 0, select(failed, 1.0, 0.0))
    return bad


@njit(cache=True, error_model="numpy", inline="always")
def _lane_step(S, SN, P, TH, W, WS, AB, C, INC, FL, LIN, ACT, c0, iw, hs, qs, dims, any_linear):  # noqa: ANN001
    # Advance all lanes one step: new state into SN, return increments into INC, failure
    # (1.0/0.0) into FL. Returns the mask of active lanes outside the polynomials' ranges,
    # which the caller recomputes exactly. any_linear: 0 no lane has a learned reward, 1 the
    # lanes' own weights W, 2 one reward WS shared by all lanes (a scalar broadcast instead of
    # a vector load per weight: the weight stream is what bounds the step; the same bits as 1).
    # The reward's sums use fused multiply-adds (one uop instead of two: 7% faster per step,
    # measured): the reward never feeds back into the episode, so only returns move, by
    # round-off; the policy's sums stay unfused, as the scalar kernel's.
    norm, bad = _features(S, C, AB, c0, iw, hs, qs, dims)
    tt, wt = _products(TH, W, WS, AB, C, any_linear)
    act = tt / norm
    act = select(act > 1.0, 1.0, act)
    act = select(act < -1.0, -1.0, act)
    store(INC, 0, select(load(LIN, 0) > 0.0, wt / norm, 1.0))
    bad = bad | _physics(S, SN, P, FL, act)
    return bad & (load(ACT, 0) > 0.0)


@njit(cache=True, error_model="numpy", inline="always")
def load_lane(ln, s0, params, theta, w, linear, max_steps, S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT):  # noqa: ANN001
    """Start an episode in lane ln: its state, parameters, weights and step cap."""
    for j in range(4):
        S[j * L + ln] = s0[j]
    for j in range(8):
        P[j * L + ln] = params[j]
    for k in range(_N):
        TH[k * L + ln] = theta[k]
        THR[ln, k] = theta[k]
        wk = w[k] if linear else 0.0
        W[k * L + ln] = wk
        WR[ln, k] = wk
    RET[ln] = 0.0
    T[ln] = 0.0
    MAXT[ln] = max_steps
    LIN[ln] = 1.0 if linear else 0.0
    ACT[ln] = 1.0


@njit(cache=True, error_model="numpy", inline="always")
def idle_lane(ln, S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT):  # noqa: ANN001
    """Park lane ln: upright at rest, zero weights, benign parameters, never done."""
    for j in range(4):
        S[j * L + ln] = 0.0
    for j in range(8):
        P[j * L + ln] = 1.0
    for k in range(_N):
        TH[k * L + ln] = 0.0
        W[k * L + ln] = 0.0
        THR[ln, k] = 0.0
        WR[ln, k] = 0.0
    RET[ln] = 0.0
    T[ln] = 0.0
    MAXT[ln] = np.inf
    LIN[ln] = 0.0
    ACT[ln] = 0.0


@njit(cache=True, error_model="numpy")
def new_buffers():  # noqa: ANN201
    """(S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV): all lanes idle."""
    S = np.zeros(4 * L)
    SN = np.zeros(4 * L)
    P = np.ones(8 * L)
    TH = np.zeros(_N * L)
    W = np.zeros(_N * L)
    THR = np.zeros((L, _N))
    WR = np.zeros((L, _N))
    AB = np.zeros(32 * L)
    C = np.zeros(24 * L)
    INC = np.zeros(L)
    FL = np.zeros(L)
    RET = np.zeros(L)
    T = np.zeros(L)
    MAXT = np.full(L, np.inf)
    LIN = np.zeros(L)
    ACT = np.zeros(L)
    EV = np.zeros(L)
    return S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV


@njit(cache=True, error_model="numpy", inline="always")
def _commit(S, SN, INC, FL, RET, T, MAXT, ACT, EV):  # noqa: ANN001
    # Accept the computed step: state, return, step count; EV = 1.0 where an episode ended.
    for j in range(4):
        store(S, j * L, load(SN, j * L))
    store(RET, 0, load(RET, 0) + load(INC, 0))
    t = load(T, 0) + 1.0
    store(T, 0, t)
    done = ((load(FL, 0) > 0.0) | (t >= load(MAXT, 0))) & (load(ACT, 0) > 0.0)
    store(EV, 0, select(done, 1.0, 0.0))
    return any_lane(done)


@njit(cache=True, error_model="numpy", inline="always")
def linear_mode(LIN, ACT, shared):  # noqa: ANN001
    """The reward pass the active lanes need: 0 none learned, 1 per-lane weights, 2 shared.

    Re-evaluated whenever lanes are refilled, so a batch whose learned-reward episodes have
    all ended stops paying for their weight stream. ``shared``: every learned reward of the
    batch is the one in ``WS``.
    """
    for ln in range(L):
        if ACT[ln] > 0.0 and LIN[ln] > 0.0:
            return 2 if shared else 1
    return 0


@njit(cache=True, error_model="numpy")
def shared_reward(ws, linear, WS):  # noqa: ANN001
    """True (and WS = that row) when every row of ``ws`` with ``linear`` set is the same."""
    first = -1
    for e in range(ws.shape[0]):
        if not linear[e]:
            continue
        if first < 0:
            first = e
            continue
        for k in range(ws.shape[1]):
            if ws[e, k] != ws[first, k]:
                return False
    if first >= 0:
        for k in range(WS.shape[0]):
            WS[k] = ws[first, k]
    return True


@njit(cache=True, error_model="numpy")
def run_steps(S, SN, P, TH, W, WS, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV, c0, iw, hs, qs, dims,
              any_linear):  # noqa: ANN001
    """Step all lanes until an episode ends (code 0) or a lane needs the exact path (1).

    Returns (code, lockstep steps taken). On 0 the step is committed and ``EV`` marks the
    lanes that ended. On 1 nothing is committed: ``SN``, ``INC`` and ``FL`` hold the vector
    step and ``EV`` marks the lanes to recompute with `patch_and_commit`. ``any_linear``:
    see `linear_mode` (``WS`` the shared reward of mode 2). The loop holds
    no call at all: a call in it, even on a branch never taken, slowed every step by 30%
    (measured), so everything rare happens in the caller.
    """
    n = 0
    while True:
        n += 1
        bad = _lane_step(S, SN, P, TH, W, WS, AB, C, INC, FL, LIN, ACT, c0, iw, hs, qs, dims, any_linear)
        if any_lane(bad):
            store(EV, 0, select(bad, 1.0, 0.0))
            return 1, n
        if _commit(S, SN, INC, FL, RET, T, MAXT, ACT, EV):
            return 0, n


@njit(cache=True, error_model="numpy")
def patch_and_commit(S, SN, P, THR, WR, INC, FL, RET, T, MAXT, LIN, ACT, EV, dims, centers, counts,
                     inv_widths, steps, g, a, b, spn):  # noqa: ANN001
    """After `run_steps` returned 1: recompute the marked lanes exactly, then commit.

    Returns True when an episode ended (``EV`` marks which).
    """
    for ln in range(L):
        if EV[ln] > 0.0:
            inc, failed = _exact_lane_step(ln, S, P, THR, WR, LIN, dims, centers, counts, inv_widths,
                                           steps, g, a, b, spn)
            for j in range(4):
                SN[j * L + ln] = spn[12 + j]
            INC[ln] = inc
            FL[ln] = 1.0 if failed else 0.0
    return _commit(S, SN, INC, FL, RET, T, MAXT, ACT, EV)


@njit(cache=True, error_model="numpy")
def new_scratch(n_max):  # noqa: ANN001, ANN201
    """(g, a, b, spn): scratch of the exact per-lane path for a grid of n_max centers per row.

    Calls with more than 30 arguments compile to a star-call that numba cannot inline, so
    the state, parameters and next state of the exact path share one array ``spn``.
    """
    return np.empty((4, n_max)), np.empty(_N + 1), np.empty(_N + 1), np.empty(16)


@njit(cache=True, error_model="numpy")
def lane_episodes(starts, params, thetas, ws, linear, max_steps, c0, hs, qs, dims, centers, counts,
                  inv_widths, steps, out_steps, out_ret, out_failed):  # noqa: ANN001
    """Run the queue of episodes e = 0 .. E-1 on the lanes, refilling lanes as episodes end.

    Learned-reward episodes are queued first (results do not depend on the order). Episode
    e starts at ``starts[e]`` with parameters ``params[e]`` (CartPoleParams layout),
    policy ``thetas[e]``, reward ``ws[e]`` if ``linear[e]`` (else +1 per step) and cap
    ``max_steps[e]``; its steps, return and failure flag go to the ``out_*`` arrays.
    Returns the lane-steps spent, busy and idle (steps / spent is the lanes' utilisation).
    """
    n_ep = starts.shape[0]
    S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV = new_buffers()
    g, a, b, spn = new_scratch(centers.shape[1])
    WS = np.zeros(_N)
    shared = shared_reward(ws, linear, WS)
    # Learned-reward episodes first: lanes then run the reward pass only while any is left.
    order = np.argsort(~linear, kind="mergesort")
    episode = np.full(L, -1, dtype=np.int64)
    nxt = 0
    active = 0
    for ln in range(L):
        if nxt < n_ep:
            e = order[nxt]
            load_lane(ln, starts[e], params[e], thetas[e], ws[e], linear[e], max_steps[e],
                      S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT)
            episode[ln] = e
            nxt += 1
            active += 1
    spent = 0
    mode = linear_mode(LIN, ACT, shared)
    while active > 0:
        code, n = run_steps(S, SN, P, TH, W, WS, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV, c0, inv_widths,
                            hs, qs, dims, mode)
        spent += n * L
        if code == 1 and not patch_and_commit(S, SN, P, THR, WR, INC, FL, RET, T, MAXT, LIN, ACT, EV, dims,
                                              centers, counts, inv_widths, steps, g, a, b, spn):
            continue
        for ln in range(L):
            if EV[ln] == 0.0:
                continue
            e = episode[ln]
            out_steps[e] = int(T[ln])
            out_ret[e] = RET[ln]
            out_failed[e] = FL[ln] > 0.0
            if nxt < n_ep:
                e = order[nxt]
                load_lane(ln, starts[e], params[e], thetas[e], ws[e], linear[e], max_steps[e],
                          S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT)
                episode[ln] = e
                nxt += 1
            else:
                idle_lane(ln, S, P, TH, W, THR, WR, RET, T, MAXT, LIN, ACT)
                episode[ln] = -1
                active -= 1
        mode = linear_mode(LIN, ACT, shared)
    return spent


@njit(cache=True, error_model="numpy")
def _time_features(n, S, C, AB, c0, iw, hs, qs, dims):  # noqa: ANN001
    acc = splat(0.0)
    for _ in range(n):
        # Each step waits on the previous one (0 * x is kept: no fast-math), as in the kernel.
        store(S, 0, load(S, 0) + acc * 0.0)
        norm, bad = _features(S, C, AB, c0, iw, hs, qs, dims)
        acc = norm
    return lane(acc, 0)


@njit(cache=True, error_model="numpy")
def _time_products(n, TH, W, WS, AB, C, mode):  # noqa: ANN001
    acc = splat(0.0)
    for _ in range(n):
        store(AB, 16 * L, load(AB, 16 * L) + acc * 0.0)
        tt, wt = _products(TH, W, WS, AB, C, mode)
        acc = tt + wt
    return lane(acc, 0)


@njit(cache=True, error_model="numpy")
def _time_physics(n, S, SN, P, FL, S0):  # noqa: ANN001
    for k in range(n):
        if k % 64 == 0:  # back to the start before the pole has fallen far
            for j in range(4 * L):
                S[j] = S0[j]
        _physics(S, SN, P, FL, splat(0.3))
        for j in range(4):
            store(S, j * L, load(SN, j * L))
    return SN[0]


def component_seconds(n: int = 200_000, mode: int = 1) -> dict[str, float]:
    """CPU seconds of n lockstep steps of each part of the lane step, on its own (one core).

    ``physics`` (cartpole_step), ``features`` (the grid's rows and outer products), ``weights``
    (theta . f and, for ``mode`` 1 or 2, a learned reward's w . f: per-lane or shared weights,
    see `linear_mode`). Each part's steps wait on each other as in the kernel, so the
    three add up to about the kernel's own time per step.
    """
    import time

    S, SN, P, TH, W, THR, WR, AB, C, INC, FL, RET, T, MAXT, LIN, ACT, EV = new_buffers()
    rng = np.random.default_rng(0)
    S[:] = rng.uniform(-0.05, 0.05, S.shape[0])
    S0 = S.copy()
    TH[:] = rng.normal(size=TH.shape[0])
    W[:] = rng.normal(size=W.shape[0])
    WS = rng.normal(size=_N)
    AB[:] = rng.uniform(0.0, 1.0, AB.shape[0])
    from soaprl.rl.rollout import kernel_grid
    from soaprl.tasks.cartpole.features import cartpole_policy_features
    from soaprl.tasks.cartpole.physics import CartPoleParams

    params = CartPoleParams().as_array()
    for j in range(8):
        P[j * L:(j + 1) * L] = params[j]
    dims, centers, counts, iw, steps = kernel_grid(cartpole_policy_features())
    c0 = np.ascontiguousarray(centers[:, 0])
    hs, qs = np.ascontiguousarray(steps[:, 0]), np.ascontiguousarray(steps[:, 1])
    calls = {
        "features": lambda k: _time_features(k, S, C, AB, c0, iw, hs, qs, dims),
        "weights": lambda k: _time_products(k, TH, W, WS, AB, C, mode),
        "physics": lambda k: _time_physics(k, S, SN, P, FL, S0),
    }
    out = {}
    for name, fn in calls.items():
        fn(10)  # compile / load the cache
        best = float("inf")
        for _ in range(3):
            t = time.thread_time()
            fn(n)
            best = min(best, time.thread_time() - t)
        out[name] = best
    return out

