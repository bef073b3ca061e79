"""Compiled cart-pole episodes: physics, policy, reward and termination in one numba call.

The grid arithmetic (factorized RBF features, bilinear products) is the core's
`soaprl.rl.grid_kernels`; this module adds the cart-pole's physics and its
4 x 4 x 4 x 4 special case. See `soaprl.rl.grid_kernels` for the factorization.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from soaprl.rl.grid_kernels import (
    REWARD_BASELINE,
    REWARD_LINEAR,
    TINY,
    _row_direct,
    _value_on_grid,
    bilinear,
    grid_factors,
    grid_outer,
)
from soaprl.tasks.cartpole.physics import cartpole_step

__all__ = ["REWARD_BASELINE", "REWARD_LINEAR", "cartpole_episode", "cartpole_episode_4x4"]


@njit(cache=True, error_model="numpy")
def cartpole_episode(
    s0,
    params,
    theta,
    p_dims,
    p_centers,
    p_counts,
    p_inv_widths,
    p_steps,
    p_normalized,
    reward_kind,
    w,
    r_dims,
    r_centers,
    r_counts,
    r_inv_widths,
    r_steps,
    r_normalized,
    shared,
    max_steps,
    states_out,
):  # noqa: ANN001
    """Run one episode from ``s0``; return (steps balanced, return, ended by failure).

    The return sums r(s_t) over the states the actions were taken in, s_0 .. s_{T-1} (the
    states SOAP sums features over); the baseline reward is +1 per step, so its return equals
    the steps balanced. ``shared`` means the reward grid is the policy grid. When
    ``states_out`` has ``max_steps`` rows the visited states are written there.
    """
    record = states_out.shape[0] >= max_steps
    n_scratch = max(theta.shape[0], w.shape[0]) + 1
    g = np.empty((p_dims.shape[0], p_centers.shape[1]))
    rg = np.empty((r_dims.shape[0], r_centers.shape[1]))
    a_buf = np.empty(n_scratch)
    b_buf = np.empty(n_scratch)
    ra_buf = np.empty(n_scratch)
    rb_buf = np.empty(n_scratch)
    s = s0.copy()
    nxt = np.empty(4)
    ret = 0.0
    steps = 0
    failed = False
    for t in range(max_steps):
        if record:
            for j in range(4):
                states_out[t, j] = s[j]
        norm = grid_factors(s, p_dims, p_centers, p_counts, p_inv_widths, p_steps, p_normalized, g)
        n_a, n_b = grid_outer(g, p_counts, a_buf, b_buf)
        act = bilinear(theta, a_buf, n_a, b_buf, n_b) / norm
        if act > 1.0:
            act = 1.0
        elif act < -1.0:
            act = -1.0
        if reward_kind == REWARD_LINEAR:
            if shared:
                ret += bilinear(w, a_buf, n_a, b_buf, n_b) / norm
            else:
                ret += _value_on_grid(
                w, s, r_dims, r_centers, r_counts, r_inv_widths, r_steps, r_normalized,
                rg, ra_buf, rb_buf,
            )
        else:
            ret += 1.0
        failed = cartpole_step(s, act, params, nxt)
        s, nxt = nxt, s
        steps = t + 1
        if failed:
            break
    return steps, ret, failed


@njit(cache=True, error_model="numpy", inline="always")
def _factors_4x4(state, dims, centers, inv_widths, steps, g):  # noqa: ANN001
    # grid_factors for 4 dims x 4 evenly spaced centers, normalized, with literal bounds.
    norm = 1.0
    for i in range(4):
        s = state[dims[i]]
        h = steps[i, 0]
        z = (s - centers[i, 0]) * inv_widths[i]
        v = np.exp(-0.5 * z * z)
        ratio = np.exp(h * z - 0.5 * h * h)
        g[i, 0] = v
        total = v
        for k in range(1, 4):
            v *= ratio
            ratio *= steps[i, 1]
            g[i, k] = v
            total += v
        if not (total > TINY and total < 1.0 / TINY):
            total = _row_direct(s, centers, i, 4, inv_widths[i], True, g)
        norm *= total
    return norm


@njit(cache=True, error_model="numpy", inline="always")
def _value_4x4(weights, g, a, b):  # noqa: ANN001
    # grid_outer + bilinear for 4 x 4 x 4 x 4 with literal bounds (same sums, same order).
    for i in range(4):
        for j in range(4):
            a[i * 4 + j] = g[0, i] * g[1, j]
            b[i * 4 + j] = g[2, i] * g[3, j]
    total = 0.0
    for p in range(0, 16, 4):
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        c3 = 0.0
        for q in range(16):
            bq = b[q]
            c0 += weights[p * 16 + q] * bq
            c1 += weights[p * 16 + 16 + q] * bq
            c2 += weights[p * 16 + 32 + q] * bq
            c3 += weights[p * 16 + 48 + q] * bq
        total += a[p] * c0 + a[p + 1] * c1 + a[p + 2] * c2 + a[p + 3] * c3
    return total


@njit(cache=True, error_model="numpy", inline="always")
def _value_pair_4x4(theta, w, g, a, b):  # noqa: ANN001
    # Two _value_4x4 on one grid in one pass: the outer products once, both weight tables
    # read in the same sweep. Each sum keeps _value_4x4's order, so the values are identical.
    for i in range(4):
        for j in range(4):
            a[i * 4 + j] = g[0, i] * g[1, j]
            b[i * 4 + j] = g[2, i] * g[3, j]
    t_total = 0.0
    w_total = 0.0
    for p in range(0, 16, 4):
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        c3 = 0.0
        d0 = 0.0
        d1 = 0.0
        d2 = 0.0
        d3 = 0.0
        for q in range(16):
            bq = b[q]
            c0 += theta[p * 16 + q] * bq
            c1 += theta[p * 16 + 16 + q] * bq
            c2 += theta[p * 16 + 32 + q] * bq
            c3 += theta[p * 16 + 48 + q] * bq
            d0 += w[p * 16 + q] * bq
            d1 += w[p * 16 + 16 + q] * bq
            d2 += w[p * 16 + 32 + q] * bq
            d3 += w[p * 16 + 48 + q] * bq
        t_total += a[p] * c0 + a[p + 1] * c1 + a[p + 2] * c2 + a[p + 3] * c3
        w_total += a[p] * d0 + a[p + 1] * d1 + a[p + 2] * d2 + a[p + 3] * d3
    return t_total, w_total


@njit(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract", "reassoc"})
def cartpole_episode_4x4(
    s0,
    params,
    theta,
    p_dims,
    p_centers,
    p_inv_widths,
    p_steps,
    reward_kind,
    w,
    r_dims,
    r_centers,
    r_counts,
    r_inv_widths,
    r_steps,
    r_normalized,
    shared,
    max_steps,
    states_out,
):  # noqa: ANN001
    """`cartpole_episode` for the cart-pole's own policy grid: 4 x 4 x 4 x 4 normalized
    RBFs on evenly spaced centers.

    Literal loop bounds let the compiler unroll everything, measured 1.3-1.45x faster than
    the general kernel; a learned reward on the policy's grid shares one pass over the outer
    products with the policy; and the sums may be reassociated (fastmath without nnan/ninf,
    so the NaN guards stay), which vectorizes them: another 1.5x (7.7M vs 5.2M steps/s with
    a learned reward). Reassociation changes results in the last bits against the general
    kernel and the Python reference (tests compare to 1e-9), and may across CPU types (a
    cluster of mixed CPUs: set NUMBA_CPU_NAME=generic on every node); on one machine type
    results stay bit-identical whatever the executor or worker count.
    """
    record = states_out.shape[0] >= max_steps
    g = np.empty((4, 4))
    a_buf = np.empty(16)
    b_buf = np.empty(16)
    n_scratch = w.shape[0] + 1
    rg = np.empty((r_dims.shape[0], r_centers.shape[1]))
    ra_buf = np.empty(n_scratch)
    rb_buf = np.empty(n_scratch)
    s = s0.copy()
    nxt = np.empty(4)
    ret = 0.0
    steps = 0
    failed = False
    for t in range(max_steps):
        if record:
            for j in range(4):
                states_out[t, j] = s[j]
        norm = _factors_4x4(s, p_dims, p_centers, p_inv_widths, p_steps, g)
        both = reward_kind == REWARD_LINEAR and shared
        if both:
            act, r = _value_pair_4x4(theta, w, g, a_buf, b_buf)
            act /= norm
            ret += r / norm
        else:
            act = _value_4x4(theta, g, a_buf, b_buf) / norm
        if act > 1.0:
            act = 1.0
        elif act < -1.0:
            act = -1.0
        if both:
            pass
        elif reward_kind == REWARD_LINEAR:
            ret += _value_on_grid(
                w, s, r_dims, r_centers, r_counts, r_inv_widths, r_steps, r_normalized,
                rg, ra_buf, rb_buf,
            )
        else:
            ret += 1.0
        failed = cartpole_step(s, act, params, nxt)
        s, nxt = nxt, s
        steps = t + 1
        if failed:
            break
    return steps, ret, failed
