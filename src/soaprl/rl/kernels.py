"""Compiled cart-pole episodes: physics, policy, reward and termination in one numba call.

An episode is one call of :func:`cartpole_episode`; nothing runs in Python per step. The
policy a = clip(theta . f(s), -1, 1) and the reward r = w . phi(s) never build the feature
vector: a tensor-product grid's features are the outer product of per-dimension factors, so
the grid is split into two halves with outer products A (first dims) and B (last dims), and
theta . f = A^T Theta B / Z with Theta = theta viewed as a (len A, len B) matrix and Z the
product of the per-dimension normalizers (8 exps, 32 products and one 16x16 matrix-vector
product per step for the 4x4x4x4 cart-pole grid). The matrix-vector product runs four rows at
a time so the additions of different rows overlap instead of waiting on one another. With a
shared grid the reward reuses the policy's factors and outer products. The small helpers are
inlined into the episode loop (``inline="always"``: 1.5x faster than calls, measured), and
the cart-pole's own 4 x 4 x 4 x 4 grid has its own episode kernel with literal loop bounds,
:func:`cartpole_episode_4x4` (another 1.35x); :func:`cartpole_episode` serves every other
grid. Both compute the same sums in the same order.

Exploration is in parameter space (one perturbed theta per episode, drawn by the search in
Python), so the kernel is deterministic: same inputs, same episode. The sums are ordered
differently from ``theta @ spec(state)``, so results agree with the plain-Python path of
:mod:`soaprl.rl.reference` to round-off, not bit for bit; they are bit-identical from run to
run on one machine. Compiled with ``error_model="numpy"`` so divisions skip Python's
zero-check branch (measured 30% faster). The general kernel keeps strict IEEE arithmetic;
the 4x4 kernel may reassociate its sums (see :func:`cartpole_episode_4x4`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from soaprl.envs.cartpole_physics import cartpole_step

#: reward_kind values understood by :func:`cartpole_episode`.
REWARD_BASELINE = 0
REWARD_LINEAR = 1


#: A row sum outside [TINY, 1 / TINY] is recomputed center by center and normalized on its own,
#: so products of rows can neither underflow nor lose precision in subnormals.
TINY = 1e-100


@njit(cache=True, error_model="numpy", inline="always")
def _row_direct(s, centers, i, n, inv_width, normalized, g):  # noqa: ANN001
    # One exp per center; the row normalized on its own (so it sums to 1), and one-hot at the
    # nearest center where every Gaussian underflows, the fallback of rbf_into. Inlined: a
    # call here forces g out of registers and cost 30% per step (measured), even untaken.
    total = 0.0
    for c in range(n):
        z = (s - centers[i, c]) * inv_width
        v = np.exp(-0.5 * z * z)
        g[i, c] = v
        total += v
    if total <= 0.0:
        best = 0
        for c in range(n):
            if abs(s - centers[i, c]) < abs(s - centers[i, best]):
                best = c
        for c in range(n):
            g[i, c] = 1.0 if c == best else 0.0
        return 1.0
    if normalized:
        for c in range(n):
            g[i, c] /= total
        return 1.0
    return total


@njit(cache=True, error_model="numpy", inline="always")
def grid_factors(state, dims, centers, counts, inv_widths, steps, normalized, g):  # noqa: ANN001
    """1-D Gaussian factors into ``g`` (n_dims, n_max); returns their normalizer.

    Row i holds exp(-0.5 ((s_i - c_ik) / width_i)^2); the returned normalizer is the product of
    the row sums (the sum of all grid features), or 1 for an unnormalized grid, so features =
    outer product of the rows / normalizer. For evenly spaced centers
    (``steps[i] = (h, exp(-h^2))`` with h the spacing over the width, h > 0) the row follows
    the recurrence e_(k+1) = e_k exp(h z_k - h^2 / 2) with z_(k+1) = z_k - h, two exps per row
    instead of one per center and no data-dependent branches (an anchored variant with one
    exp measured slower: its branches mispredict). Far outside the grid, where the first
    Gaussian underflows, the row is recomputed center by center with the nearest-center
    fallback of :func:`soaprl.features.rbf_into`.
    """
    norm = 1.0
    for i in range(dims.shape[0]):
        s = state[dims[i]]
        n = counts[i]
        h = steps[i, 0]
        total = 0.0
        if h > 0.0:
            z = (s - centers[i, 0]) * inv_widths[i]
            v = np.exp(-0.5 * z * z)
            ratio = np.exp(h * z - 0.5 * h * h)
            g[i, 0] = v
            total = v
            for k in range(1, n):
                v *= ratio
                ratio *= steps[i, 1]
                g[i, k] = v
                total += v
        if not (total > TINY and total < 1.0 / TINY):
            total = _row_direct(s, centers, i, n, inv_widths[i], normalized, g)
        norm *= total
    return norm if normalized else 1.0


@njit(cache=True, error_model="numpy", inline="always")
def outer_into(g, counts, lo, hi, out):  # noqa: ANN001
    """Row-major outer product of rows ``lo`` .. ``hi``-1 of ``g`` into ``out``; returns its size.

    An empty range gives the single entry 1; one and two rows (the cart-pole's halves) take
    direct loops, more rows the general in-place expansion.
    """
    if hi - lo == 1:
        for c in range(counts[lo]):
            out[c] = g[lo, c]
        return counts[lo]
    if hi - lo == 2:
        n0 = counts[lo]
        n1 = counts[lo + 1]
        for i in range(n0):
            gi = g[lo, i]
            for j in range(n1):
                out[i * n1 + j] = gi * g[lo + 1, j]
        return n0 * n1
    out[0] = 1.0
    size = 1
    for i in range(lo, hi):
        n = counts[i]
        for k in range(size - 1, -1, -1):
            base = out[k]
            for c in range(n - 1, -1, -1):
                out[k * n + c] = base * g[i, c]
        size *= n
    return size


@njit(cache=True, error_model="numpy", inline="always")
def bilinear(weights, a, n_a, b, n_b):  # noqa: ANN001
    """sum_p a[p] sum_q weights[p * n_b + q] b[q], four rows of the matrix at a time."""
    total = 0.0
    p = 0
    while p + 4 <= n_a:
        r0 = p * n_b
        r1 = r0 + n_b
        r2 = r1 + n_b
        r3 = r2 + n_b
        c0 = 0.0
        c1 = 0.0
        c2 = 0.0
        c3 = 0.0
        for q in range(n_b):
            bq = b[q]
            c0 += weights[r0 + q] * bq
            c1 += weights[r1 + q] * bq
            c2 += weights[r2 + q] * bq
            c3 += weights[r3 + q] * bq
        total += a[p] * c0 + a[p + 1] * c1 + a[p + 2] * c2 + a[p + 3] * c3
        p += 4
    while p < n_a:
        r0 = p * n_b
        c0 = 0.0
        for q in range(n_b):
            c0 += weights[r0 + q] * b[q]
        total += a[p] * c0
        p += 1
    return total


@njit(cache=True, error_model="numpy")
def _grid_outer_nd(g, counts, a, b):  # noqa: ANN001
    half = counts.shape[0] // 2
    return outer_into(g, counts, 0, half, a), outer_into(g, counts, half, counts.shape[0], b)


@njit(cache=True, error_model="numpy", inline="always")
def grid_outer(g, counts, a, b):  # noqa: ANN001
    """Outer products of the first and the second half of the rows of ``g`` into a and b.

    Returns (len a, len b); then weights . features = bilinear(weights, a, b) / normalizer.
    Four-dimensional grids (the cart-pole's) take an inlined path with literal bounds, other
    grids a called one: with the general code inlined as well, the 4-D episode ran 1.5x
    slower (measured).
    """
    if counts.shape[0] == 4:
        return outer_into(g, counts, 0, 2, a), outer_into(g, counts, 2, 4, b)
    return _grid_outer_nd(g, counts, a, b)


@njit(cache=True, error_model="numpy")
def _value_on_grid(w, s, dims, centers, counts, inv_widths, steps, normalized, g, a, b):  # noqa: ANN001
    # A real call, not inlined: a reward on its own grid is the rare case, and inlining it
    # into the episode loop slowed the shared-grid loop by ~30% (measured).
    norm = grid_factors(s, dims, centers, counts, inv_widths, steps, normalized, g)
    n_a, n_b = grid_outer(g, counts, a, b)
    return bilinear(w, a, n_a, b, n_b) / norm


@njit(cache=True, error_model="numpy")
def grid_value(weights, state, dims, centers, counts, inv_widths, steps, normalized):  # noqa: ANN001
    """weights . features(state) through the kernels' factorization (tests and one-offs)."""
    g = np.empty((dims.shape[0], centers.shape[1]))
    a = np.empty(weights.shape[0] + 1)
    b = np.empty(weights.shape[0] + 1)
    norm = grid_factors(state, dims, centers, counts, inv_widths, steps, normalized, g)
    n_a, n_b = grid_outer(g, counts, a, b)
    return bilinear(weights, a, n_a, b, n_b) / norm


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
    """:func:`cartpole_episode` for the cart-pole's own policy grid: 4 x 4 x 4 x 4 normalized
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
