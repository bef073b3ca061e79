"""Compiled RBF-grid arithmetic shared by every task's episode kernels (numba).

A policy a = clip(theta . f(s)) and a reward r = w . phi(s) never build the feature vector:
a tensor-product grid's features are the outer product of per-dimension factors, so the grid
is split into two halves with outer products A (first dims) and B (last dims), and
theta . f = A^T Theta B / Z with Theta = theta viewed as a (len A, len B) matrix and Z the
product of the per-dimension normalizers (8 exps, 32 products and one 16x16 matrix-vector
product per step for a 4x4x4x4 grid). The matrix-vector product runs four rows at a time so
the additions of different rows overlap instead of waiting on one another. The small helpers
are ``inline="always"`` so an episode loop that calls them keeps its buffers in registers
(1.5x faster than calls, measured).

The sums are ordered differently from ``theta @ spec(state)``, so results agree with plain
numpy to round-off, not bit for bit; they are bit-identical from run to run on one machine.
Compiled with ``error_model="numpy"`` so divisions skip Python's zero-check branch (measured
30% faster).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: reward_kind values of the compiled episode kernels: the env's own reward, or a linear one.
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
    fallback of `soaprl.features.rbf_into`.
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


