"""Explicit SIMD for numba kernels: a float64 vector type, its operations, and the start-up check.

Why explicit vectors. A kernel that steps L independent episodes in lockstep (one per SIMD
lane) is only fast if every per-step operation runs on all lanes at once. Left to LLVM's
auto-vectorizers that is fragile: a lane loop with a constant trip count is fully unrolled
before the loop vectorizer sees it, the SLP vectorizer then gives up on deep expression trees
or on what it cannot prove about aliasing (measured here: 0.5-1.6x the scalar kernel,
depending on loop shapes and LLVM thresholds, with spills). So lanes are a numba type,
`vec` (``<W x double>`` in LLVM IR), and kernels are written on it: ``a * b + c`` is
one vector multiply and one add on all lanes, in registers, whatever the optimizer's
heuristics. No global LLVM option is touched (alias-analysis and unroll thresholds would
change how *every* later numba function compiles, the reassociated 4x4 kernel included, so
its bits could differ between processes that did and did not import this module).

Rounding: every operation is a plain IEEE operation (no fast-math flags) and multiply-add is
fused only where a kernel calls `fma` explicitly, so a lane computes exactly what the
same scalar code computes, on any CPU; LLVM may not reorder anything.

Width. `WIDTH` lanes per vector (8 doubles = 512 bits by default; 4 or 16 by
``SOAPRL_SIMD_WIDTH`` or the start-up check's cached choice). On an AVX2 CPU LLVM splits an
8-wide operation into two 256-bit halves, which also gives two independent dependency chains
per operation; on an AVX-512 CPU it is one zmm operation. The "prefer 256-bit vectors" tuning
of numba's Xeon targets (which the issue's prototype had to lift with ``NUMBA_CPU_FEATURES``)
steers only LLVM's auto-vectorizers, not explicit vector types: compiled for
``NUMBA_CPU_NAME=icelake-server`` with its default features, these operations are zmm
instructions (checked). Nothing here requires AVX-512 or even AVX2 (``NUMBA_CPU_NAME=haswell``
and ``generic`` work; without AVX the vectors become SSE pairs).

Start-up checks. Which numba target and width the lanes are built for is measured once per
CPU model by `soaprl.rl.simd_target` (candidates in subprocesses, the choice cached and
applied at ``import soaprl``). Within a process, `choose` runs a kernel's self-test
once: the vectorized path must agree with the scalar one and be faster, else the scalar path
is used and one warning line says why. ``SOAPRL_SIMD=0`` forces the scalar path,
``SOAPRL_SIMD=1`` skips the timing (not the agreement test).
"""

from __future__ import annotations

import operator
import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core.datamodel import models, register_default
from numba.core.extending import intrinsic, overload

#: The width kernels are written for unless the start-up check chose another one.
DEFAULT_WIDTH = 8
#: Widths the start-up check may choose (8 doubles = 512 bits; 4 = one AVX2 register).
WIDTHS = (4, 8, 16)


def _width_from_env() -> int:
    raw = os.environ.get("SOAPRL_SIMD_WIDTH", "").strip()
    if not raw:
        from soaprl.rl.simd_target import chosen_width

        return chosen_width(DEFAULT_WIDTH)
    if not raw.isdigit() or int(raw) not in WIDTHS:
        from soaprl.errors import SoaprlError

        raise SoaprlError(f"SOAPRL_SIMD_WIDTH={raw!r}: choose one of {', '.join(map(str, WIDTHS))}")
    return int(raw)


#: Lanes per vector, fixed for the process when this module is imported (``SOAPRL_SIMD_WIDTH``,
#: else the start-up check's cached choice, else `DEFAULT_WIDTH`). numba's cache does
#: not notice a change of a global its kernels read (commit e523c91), so kernels compiled for
#: another width are cached in their own directory (`_separate_cache`).
WIDTH = _width_from_env()


def _separate_cache() -> None:
    # Every numba function decorated after this point (the lane kernels import this module
    # first) caches under a directory of its own width; width-independent ones that land there
    # too only cost one extra compilation.
    if WIDTH == DEFAULT_WIDTH:
        return
    from numba.core import config

    base = config.CACHE_DIR or os.path.join(os.path.expanduser("~"), ".cache", "soaprl", "numba")
    config.CACHE_DIR = os.path.join(base, f"simd-w{WIDTH}")


_separate_cache()

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_VF = ir.VectorType(_F64, WIDTH)
_VI = ir.VectorType(_I64, WIDTH)
_VB = ir.VectorType(ir.IntType(1), WIDTH)


class VecType(types.Type):
    """numba type of a vector of `WIDTH` float64 lanes."""

    def __init__(self) -> None:
        super().__init__(name=f"f64x{WIDTH}")


class MaskType(types.Type):
    """numba type of a lane mask (one bit per lane), the result of a vector comparison."""

    def __init__(self) -> None:
        super().__init__(name=f"mask{WIDTH}")


vec = VecType()
"""The vector type (for signatures)."""
mask = MaskType()
"""The mask type (for signatures)."""


@register_default(VecType)
class _VecModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001
        super().__init__(dmm, fe_type, _VF)


@register_default(MaskType)
class _MaskModel(models.PrimitiveModel):
    def __init__(self, dmm, fe_type):  # noqa: ANN001
        super().__init__(dmm, fe_type, _VB)


def cgutils_get_or_insert(module: ir.Module, name: str, fnty: ir.FunctionType) -> ir.Function:
    # llvmlite's declare_intrinsic does not name vector overloads; declare it by its LLVM name.
    fn = module.globals.get(name)
    return fn if fn is not None else ir.Function(module, fnty, name=name)


def _is_scalar(t: types.Type) -> bool:
    return isinstance(t, types.Float | types.Integer)


def _splat_value(context, builder, value, fromty):  # noqa: ANN001, ANN202
    value = context.cast(builder, value, fromty, types.float64)
    v = builder.insert_element(ir.Constant(_VF, ir.Undefined), value, ir.Constant(ir.IntType(32), 0))
    zeros = ir.Constant(ir.VectorType(ir.IntType(32), WIDTH), [0] * WIDTH)
    return builder.shuffle_vector(v, ir.Constant(_VF, ir.Undefined), zeros)


def _as_vec(context, builder, value, ty):  # noqa: ANN001, ANN202
    return value if isinstance(ty, VecType) else _splat_value(context, builder, value, ty)


# ---------------------------------------------------------------------------------------------
# Memory: a vector is WIDTH consecutive float64 of a contiguous 1-D array.


@intrinsic
def load(typingctx, arr, start):  # noqa: ANN001, ANN201
    """arr[start : start + WIDTH] as a vector (no bounds check: callers size their arrays)."""
    if not (isinstance(arr, types.Array) and arr.dtype == types.float64 and isinstance(start, types.Integer)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]], inbounds=True), _VF.as_pointer())
        return builder.load(ptr, align=8)

    return vec(arr, start), codegen


@intrinsic
def store(typingctx, arr, start, value):  # noqa: ANN001, ANN201
    """arr[start : start + WIDTH] = value."""
    if not (isinstance(arr, types.Array) and isinstance(start, types.Integer) and isinstance(value, VecType)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]], inbounds=True), _VF.as_pointer())
        builder.store(args[2], ptr, align=8)
        return context.get_dummy_value()

    return types.none(arr, start, value), codegen


@intrinsic
def splat(typingctx, x):  # noqa: ANN001, ANN201
    """A vector with x in every lane."""
    if not _is_scalar(x):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        return _splat_value(context, builder, args[0], sig.args[0])

    return vec(x), codegen


@intrinsic
def lane(typingctx, v, i):  # noqa: ANN001, ANN201
    """Lane i of v as a float."""
    if not (isinstance(v, VecType) and isinstance(i, types.Integer)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        return builder.extract_element(args[0], args[1])

    return types.float64(v, i), codegen


@intrinsic
def mask_lane(typingctx, m, i):  # noqa: ANN001, ANN201
    """Lane i of a mask as a bool."""
    if not (isinstance(m, MaskType) and isinstance(i, types.Integer)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        return builder.extract_element(args[0], args[1])

    return types.boolean(m, i), codegen


# ---------------------------------------------------------------------------------------------
# Arithmetic, comparisons and selects: plain IEEE operations, lane by lane.


def _binary(name: str, emit: Callable) -> Callable:  # noqa: ANN202
    @intrinsic
    def op(typingctx, a, b):  # noqa: ANN001, ANN202
        if not ((isinstance(a, VecType) or _is_scalar(a)) and (isinstance(b, VecType) or _is_scalar(b))):
            return None
        if not (isinstance(a, VecType) or isinstance(b, VecType)):
            return None

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            x = _as_vec(context, builder, args[0], sig.args[0])
            y = _as_vec(context, builder, args[1], sig.args[1])
            return emit(builder, x, y)

        return vec(a, b), codegen

    op.__name__ = name
    return op


_vadd = _binary("vadd", lambda b, x, y: b.fadd(x, y))
_vsub = _binary("vsub", lambda b, x, y: b.fsub(x, y))
_vmul = _binary("vmul", lambda b, x, y: b.fmul(x, y))
_vdiv = _binary("vdiv", lambda b, x, y: b.fdiv(x, y))


def _compare(name: str, op: str, ordered: bool) -> Callable:  # noqa: ANN202
    @intrinsic
    def cmp(typingctx, a, b):  # noqa: ANN001, ANN202
        if not ((isinstance(a, VecType) or _is_scalar(a)) and (isinstance(b, VecType) or _is_scalar(b))):
            return None
        if not (isinstance(a, VecType) or isinstance(b, VecType)):
            return None

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            x = _as_vec(context, builder, args[0], sig.args[0])
            y = _as_vec(context, builder, args[1], sig.args[1])
            if ordered:
                return builder.fcmp_ordered(op, x, y)
            return builder.fcmp_unordered(op, x, y)

        return mask(a, b), codegen

    cmp.__name__ = name
    return cmp


_vlt = _compare("vlt", "<", True)
_vgt = _compare("vgt", ">", True)
_vle = _compare("vle", "<=", True)
_vge = _compare("vge", ">=", True)
not_ge = _compare("not_ge", "<", False)
"""``not (a >= b)`` lane by lane: true where a < b or either is NaN."""
not_le = _compare("not_le", ">", False)
"""``not (a <= b)`` lane by lane: true where a > b or either is NaN."""


@intrinsic
def _vneg(typingctx, a):  # noqa: ANN001, ANN202
    if not isinstance(a, VecType):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        return builder.fneg(args[0])

    return vec(a), codegen


@intrinsic
def fma(typingctx, a, b, c):  # noqa: ANN001, ANN201
    """a * b + c rounded once (llvm.fma): only where a kernel wants the fused rounding."""
    if not all(isinstance(t, VecType) or _is_scalar(t) for t in (a, b, c)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        vals = [_as_vec(context, builder, v, t) for v, t in zip(args, sig.args, strict=True)]
        fn = cgutils_get_or_insert(builder.module, f"llvm.fma.v{WIDTH}f64", ir.FunctionType(_VF, [_VF] * 3))
        return builder.call(fn, vals)

    return vec(a, b, c), codegen


@intrinsic
def select(typingctx, m, a, b):  # noqa: ANN001, ANN201
    """a where m, else b, lane by lane."""
    if not (isinstance(m, MaskType) and all(isinstance(t, VecType) or _is_scalar(t) for t in (a, b))):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        x = _as_vec(context, builder, args[1], sig.args[1])
        y = _as_vec(context, builder, args[2], sig.args[2])
        return builder.select(args[0], x, y)

    return vec(m, a, b), codegen


def _mask_binary(name: str, emit: Callable) -> Callable:  # noqa: ANN202
    @intrinsic
    def op(typingctx, a, b):  # noqa: ANN001, ANN202
        if not (isinstance(a, MaskType) and isinstance(b, MaskType)):
            return None

        def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
            return emit(builder, args[0], args[1])

        return mask(a, b), codegen

    op.__name__ = name
    return op


_mand = _mask_binary("mand", lambda b, x, y: b.and_(x, y))
_mor = _mask_binary("mor", lambda b, x, y: b.or_(x, y))


@intrinsic
def any_lane(typingctx, m):  # noqa: ANN001, ANN201
    """True when any lane of the mask is set (one instruction: a movemask and a test)."""
    if not isinstance(m, MaskType):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        bits = builder.bitcast(args[0], ir.IntType(WIDTH))
        return builder.icmp_unsigned("!=", bits, ir.Constant(ir.IntType(WIDTH), 0))

    return types.boolean(m), codegen


@intrinsic
def no_lanes(typingctx):  # noqa: ANN001, ANN201
    """A mask with every lane clear."""

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        return ir.Constant(_VB, [0] * WIDTH)

    return mask(), codegen


@intrinsic
def pow2_of_shifted(typingctx, t, shift_bits):  # noqa: ANN001, ANN201
    """2^n for t = n + 1.5 * 2^52 (integer n in [-1022, 1023]), built from t's bits.

    The exponent's integer sits in the low mantissa bits of t; subtracting the shift's bit
    pattern recovers it without a float-to-int conversion (AVX2 has none for 64-bit lanes).
    """
    if not (isinstance(t, VecType) and isinstance(shift_bits, types.Integer)):
        return None

    def codegen(context, builder, sig, args):  # noqa: ANN001, ANN202
        bits = builder.bitcast(args[0], _VI)
        sb = builder.insert_element(ir.Constant(_VI, ir.Undefined), args[1], ir.Constant(ir.IntType(32), 0))
        sb = builder.shuffle_vector(sb, ir.Constant(_VI, ir.Undefined),
                                    ir.Constant(ir.VectorType(ir.IntType(32), WIDTH), [0] * WIDTH))
        n = builder.sub(bits, sb)
        e = builder.shl(builder.add(n, ir.Constant(_VI, [1023] * WIDTH)), ir.Constant(_VI, [52] * WIDTH))
        return builder.bitcast(e, _VF)

    return vec(t, shift_bits), codegen


# Operators on vectors (scalars broadcast), so kernels read like the scalar code they mirror.
def _register_operator(op: Callable, impl: Callable, kinds: type) -> None:
    @overload(op)
    def _ol(a, b):  # noqa: ANN001, ANN202
        if isinstance(a, kinds) or isinstance(b, kinds):
            if kinds is MaskType and not (isinstance(a, MaskType) and isinstance(b, MaskType)):
                return None
            return lambda a, b: impl(a, b)
        return None


for _op, _impl in ((operator.add, _vadd), (operator.sub, _vsub), (operator.mul, _vmul),
                   (operator.truediv, _vdiv), (operator.lt, _vlt), (operator.gt, _vgt),
                   (operator.le, _vle), (operator.ge, _vge)):
    _register_operator(_op, _impl, VecType)
for _op, _impl in ((operator.and_, _mand), (operator.or_, _mor)):
    _register_operator(_op, _impl, MaskType)


@overload(operator.neg)
def _ol_neg(a):  # noqa: ANN001, ANN202
    if isinstance(a, VecType):
        return lambda a: _vneg(a)
    return None


# ---------------------------------------------------------------------------------------------
# The start-up check: vectorized or scalar path.


@dataclass(frozen=True)
class Choice:
    """Which path a kernel family uses in this process, and why."""

    vectorized: bool
    """True: the SIMD kernel; False: the scalar fallback."""
    reason: str
    """One line: the measured speed-up, or why the scalar path is used."""


_CHOICES: dict[str, Choice] = {}


def choose(name: str, selftest: Callable[[], tuple[bool, float, float]]) -> Choice:
    """Decide once per process whether kernel family ``name`` runs vectorized.

    ``selftest()`` runs both paths on a small fixed workload and returns (agree, seconds of
    the vectorized path, seconds of the scalar path). Disagreement or no speed-up selects the
    scalar path with one warning line. ``SOAPRL_SIMD=0`` forces scalar, ``1`` skips timing.
    """
    if name in _CHOICES:
        return _CHOICES[name]
    forced = os.environ.get("SOAPRL_SIMD", "").strip()
    if forced == "0":
        choice = Choice(False, "SOAPRL_SIMD=0")
    else:
        try:
            agree, t_vec, t_scalar = selftest()
        except Exception as exc:  # a CPU/LLVM combination that cannot compile the vectors
            agree, t_vec, t_scalar = False, float("nan"), float("nan")
            reason = f"self-test failed: {type(exc).__name__}: {exc}"
        else:
            reason = f"{t_scalar / t_vec:.1f}x the scalar kernel" if t_vec > 0 else "not timed"
        if not agree:
            choice = Choice(False, reason if "failed" in reason else "vectorized and scalar kernels disagree")
        elif forced != "1" and not t_vec < t_scalar:
            choice = Choice(False, f"vectorized kernel not faster ({reason})")
        else:
            choice = Choice(True, reason)
    if not choice.vectorized and forced != "0":
        warnings.warn(f"soaprl: {name}: scalar kernel used: {choice.reason}", RuntimeWarning, stacklevel=2)
    _CHOICES[name] = choice
    return choice


def timed(fn: Callable[[], object], repeat: int = 3) -> float:
    """Best CPU time of ``repeat`` calls (the first call compiles or loads the cache).

    CPU time of this thread, not wall time: on a machine shared with other jobs the wall
    time of a short test measures the scheduler more than the kernel.
    """
    fn()
    best = float("inf")
    for _ in range(repeat):
        t = time.thread_time()
        fn()
        best = min(best, time.thread_time() - t)
    return best


@njit(cache=True)
def _smoke(x):  # noqa: ANN001
    # Exercises load/store/arithmetic so import-time typing errors surface in tests.
    v = load(x, 0)
    store(x, 0, v * 2.0 + 1.0)
    return lane(v, 0)


def smoke_test() -> bool:
    """True when the vector type compiles and computes on this CPU."""
    x = np.arange(WIDTH, dtype=np.float64)
    return _smoke(x) == 0.0 and bool(np.all(x == 2.0 * np.arange(WIDTH) + 1.0))
