"""exp, sin and cos on `soaprl.rl.simd` vectors: polynomials with no branches or tables.

libm's exp/sin/cos are scalar calls, so a lane kernel that called them would serialize its
lanes again. These polynomials vectorize and stay within 1 ulp of libm on their ranges
(tests sweep millions of points: exp at most 1 ulp apart, about 10% of results differ
from glibc in the last bit; sin/cos likewise). Outside the ranges kernels must not use them:
they flag the lane and recompute it with the exact scalar functions, so a lane's results
are always those of the scalar kernel up to these last-bit differences.

- `vexp`: x in [-700, 700] (Cody-Waite reduction x = n ln2 + r, |r| <= ln2/2, then the
  Taylor series of exp(r) to degree 13, whose truncation error is below 1e-17 relative).
- `vsincos`: |x| <= 0.78 (Taylor series to degrees 15 and 16; truncation below 1e-17).

``*_reference`` are the same formulas in plain numpy, for tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from soaprl.rl.simd import pow2_of_shifted

#: Largest |x| for which `vexp` is used (beyond it kernels take the scalar path).
EXP_RANGE = 700.0
#: Largest |x| for which `vsincos` is used.
SINCOS_RANGE = 0.78

_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01  # ln 2 with its low 32 bits cleared: n * _LN2_HI is exact
_LN2_LO = 1.90821492927058770002e-10
_SHIFT = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer held in the low bits
_SHIFT_BITS = int(np.float64(_SHIFT).view(np.int64))
_E = [1.0 / math.factorial(k) for k in range(14)]
_E2, _E3, _E4, _E5, _E6, _E7, _E8, _E9, _E10, _E11, _E12, _E13 = _E[2:]
# sin x = x + x^3 S(x^2), cos x = 1 - x^2 / 2 + x^4 C(x^2): Taylor coefficients.
_S = [(-1.0) ** k / math.factorial(2 * k + 1) for k in range(1, 8)]
_S1, _S2, _S3, _S4, _S5, _S6, _S7 = _S
_C = [(-1.0) ** k / math.factorial(2 * k) for k in range(2, 9)]
_C2, _C3, _C4, _C5, _C6, _C7, _C8 = _C


@njit(inline="always", error_model="numpy")
def vexp(x):  # noqa: ANN001
    """exp(x) lane by lane, for |x| <= `EXP_RANGE`."""
    t = x * _LOG2E + _SHIFT
    n = t - _SHIFT
    r = (x - n * _LN2_HI) - n * _LN2_LO
    p = r * _E13 + _E12
    p = p * r + _E11
    p = p * r + _E10
    p = p * r + _E9
    p = p * r + _E8
    p = p * r + _E7
    p = p * r + _E6
    p = p * r + _E5
    p = p * r + _E4
    p = p * r + _E3
    p = p * r + _E2
    # 1 + r + r^2 p with the rounding error of 1 + r carried (Fast2Sum, |r| < 1), so the
    # result is rounded about once: 0.5 ulp plus a little, instead of up to 0.85 ulp.
    hi = 1.0 + r
    lo = ((1.0 - hi) + r) + r * r * p
    return (hi + lo) * pow2_of_shifted(t, _SHIFT_BITS)


@njit(inline="always", error_model="numpy")
def vsincos(x):  # noqa: ANN001
    """(sin x, cos x) lane by lane, for |x| <= `SINCOS_RANGE`."""
    x2 = x * x
    s = x2 * _S7 + _S6
    s = s * x2 + _S5
    s = s * x2 + _S4
    s = s * x2 + _S3
    s = s * x2 + _S2
    s = s * x2 + _S1
    c = x2 * _C8 + _C7
    c = c * x2 + _C6
    c = c * x2 + _C5
    c = c * x2 + _C4
    c = c * x2 + _C3
    c = c * x2 + _C2
    # cos: the small terms first, then one rounding against 1.
    return x + x * x2 * s, 1.0 - (0.5 * x2 - x2 * x2 * c)


def vexp_reference(x: np.ndarray) -> np.ndarray:
    """`vexp` in numpy (same operations, same order)."""
    x = np.asarray(x, dtype=np.float64)
    t = x * _LOG2E + _SHIFT
    n = t - _SHIFT
    r = (x - n * _LN2_HI) - n * _LN2_LO
    p = r * _E13 + _E12
    for c in (_E11, _E10, _E9, _E8, _E7, _E6, _E5, _E4, _E3, _E2):
        p = p * r + c
    k = t.view(np.int64) - _SHIFT_BITS
    hi = 1.0 + r
    lo = ((1.0 - hi) + r) + r * r * p
    return (hi + lo) * ((k + 1023) << 52).view(np.float64)


def vsincos_reference(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`vsincos` in numpy (same operations, same order)."""
    x = np.asarray(x, dtype=np.float64)
    x2 = x * x
    s = x2 * _S7 + _S6
    for c in (_S5, _S4, _S3, _S2, _S1):
        s = s * x2 + c
    c_ = x2 * _C8 + _C7
    for c in (_C6, _C5, _C4, _C3, _C2):
        c_ = c_ * x2 + c
    # cos: the small terms first, then one rounding against 1.
    return x + x * x2 * s, 1.0 - (0.5 * x2 - x2 * x2 * c_)
