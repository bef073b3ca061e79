"""Normalized Gaussian RBF grids over chosen state dimensions, computed separably.

A tensor-product grid's feature k is a product of 1-D Gaussians, one per dimension, so the
grid needs sum(n_d) exponentials per state instead of prod(n_d); its normalizing sum is the
product of the 1-D sums, so normalizing each 1-D factor normalizes the product. The kernel
`rbf_into` does that; `rbf_reference` is the plain definition tests compare to.
Feature order is row-major: the last dimension varies fastest.

A dimension can be **periodic** (an angle): its Gaussians measure the wrapped distance to
the nearest image of each center, d - P round(d / P) with P the period, so a state just
below +pi and one just above -pi get the same features. Periodic grids go through
`rbf_periodic_into`; a spec without periodic dimensions keeps `rbf_into`, its
numbers and its JSON exactly as before (``periods`` is written only when a dimension wraps).

A spec can instead be **additive** (``additive=True``): the features are the 1-D Gaussians of
each covered dimension side by side (sum(n_d) features, not prod(n_d)), so a linear policy over
them is a sum of one function per dimension, a(s) = sum_d g_d(s_d), and the size grows linearly
with the state dimension (a 10-D state with 7 centres each: 70 features, against 7^10 for the
grid). Normalized, each dimension's block sums to 1 / n_dims, so the whole sums to 1 as a
normalized grid does (an absorbing end needs that). `rbf_sum_into` is its kernel;
`features_into` dispatches between the two families for the compiled rollouts.

A reward's spec can read the **action** too (``action_size`` > 0): its input is then the state
followed by the action in the policy's [-1, 1] units, [s, a], and ``dims`` at or past
``state_size`` cover action entries (Gaussians over a in [-1, 1] price effort: a reward over
them can learn that large pushes cost). `features_input` builds that input from an episode's
states and actions; a spec without action entries keeps its numbers and JSON as before.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from soaprl.errors import SoaprlError

SPEC_KIND = "rbf-grid"


@dataclass(frozen=True)
class RBFSpec:
    """A tensor-product grid of Gaussian RBFs over ``dims`` of the state."""

    dims: tuple[int, ...]
    """Indices of the state entries the grid covers."""
    centers: tuple[tuple[float, ...], ...]
    """Centers along each covered dimension."""
    widths: tuple[float, ...]
    """Standard deviation of the Gaussians along each covered dimension."""
    state_size: int
    """Length of the full state vector the spec applies to."""
    normalized: bool = True
    """Divide by the sum of all features, so they sum to 1."""
    names: tuple[str, ...] = ()
    """Optional names of the covered dimensions (for plots and messages)."""
    periods: tuple[float, ...] = ()
    """Period of each covered dimension, 0 where it does not wrap; empty: none wraps."""
    additive: bool = False
    """Per-dimension Gaussians side by side (sum of the counts) instead of the tensor grid
    (their product); see the module docstring."""
    action_size: int = 0
    """Action entries after the state in the input ([s, a]); 0: the features read the state only."""

    @property
    def input_size(self) -> int:
        """Length of the vector the features read: the state, then `action_size` action entries."""
        return self.state_size + self.action_size

    def __post_init__(self) -> None:
        if not self.dims:
            raise SoaprlError("an RBF grid needs at least one dimension")
        if len(self.centers) != len(self.dims) or len(self.widths) != len(self.dims):
            raise SoaprlError("RBF spec: dims, centers and widths must have the same length")
        if self.action_size < 0:
            raise SoaprlError(f"RBF spec: action_size must be >= 0, got {self.action_size}")
        if any(d < 0 or d >= self.state_size + self.action_size for d in self.dims):
            raise SoaprlError(f"RBF spec: dims {self.dims} out of range for state size {self.state_size}"
                              + (f" + {self.action_size} action entries" if self.action_size else ""))
        if any(len(c) == 0 for c in self.centers):
            raise SoaprlError("RBF spec: every dimension needs at least one center")
        if not all(np.isfinite(v) for c in self.centers for v in c):
            raise SoaprlError("RBF spec: centers must be finite numbers")
        sizes = [len(c) for c in self.centers]
        total = sum(sizes) if self.additive else math.prod(sizes)
        from soaprl.limits import MAX_FEATURES

        if total > MAX_FEATURES:
            raise SoaprlError(f"RBF spec: {total:,} features, more than soaprl allows "
                              f"({MAX_FEATURES:,}; see docs/troubleshooting.md, size limits)")
        if any(not np.isfinite(w) or w <= 0 for w in self.widths):
            raise SoaprlError(f"RBF spec: widths must be positive, got {self.widths}")
        if self.names and len(self.names) != len(self.dims):
            raise SoaprlError("RBF spec: names must match dims")
        if self.periods:
            if len(self.periods) != len(self.dims):
                raise SoaprlError("RBF spec: periods must match dims")
            if any(not np.isfinite(p) or p < 0 for p in self.periods):
                raise SoaprlError(f"RBF spec: periods must be >= 0 (0: not periodic), got {self.periods}")
            if not any(self.periods):
                # One spelling of "nothing wraps", so equal grids compare and serialize equal.
                object.__setattr__(self, "periods", ())

    @property
    def periodic(self) -> bool:
        """True when at least one covered dimension wraps around."""
        return bool(self.periods)

    @classmethod
    def grid(
        cls,
        dims: Sequence[int],
        lows: Sequence[float],
        highs: Sequence[float],
        counts: Sequence[int],
        state_size: int,
        *,
        width_scale: float = 1.0,
        normalized: bool = True,
        names: Sequence[str] = (),
        periodic: Sequence[bool] = (),
        additive: bool = False,
        action_size: int = 0,
    ) -> RBFSpec:
        """Evenly spaced centers from low to high; width = spacing * width_scale.

        A ``periodic`` dimension wraps with period high - low: low and high are the same
        point, so its n centers are low + k (high - low) / n, k = 0 .. n - 1.
        """
        dims = tuple(dims)
        wraps = tuple(bool(p) for p in periodic) or (False,) * len(dims)
        centers, widths, periods = [], [], []
        for lo, hi, n, wrap in zip(lows, highs, counts, wraps, strict=True):
            n = int(n)
            if wrap:
                spacing = (hi - lo) / n
                c = lo + spacing * np.arange(n)
                periods.append(float(hi - lo))
            else:
                c = np.linspace(lo, hi, n)
                spacing = (hi - lo) / (n - 1) if n > 1 else (hi - lo or 1.0)
                periods.append(0.0)
            centers.append(tuple(float(v) for v in c))
            widths.append(float(spacing * width_scale))
        return cls(
            tuple(int(d) for d in dims),
            tuple(centers),
            tuple(widths),
            int(state_size),
            normalized,
            tuple(names),
            tuple(periods),
            bool(additive),
            int(action_size),
        )

    @property
    def counts(self) -> tuple[int, ...]:
        """Number of centers along each covered dimension."""
        return tuple(len(c) for c in self.centers)

    @property
    def n_features(self) -> int:
        """Total number of features: the product of the counts (the sum when additive)."""
        return int(np.sum(self.counts)) if self.additive else int(np.prod(self.counts))

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(dims, centers padded to a 2-D array, counts, widths) for the numba kernels."""
        n_max = max(self.counts)
        centers = np.zeros((len(self.dims), n_max))
        for i, c in enumerate(self.centers):
            centers[i, : len(c)] = c
        return (
            np.asarray(self.dims, dtype=np.int64),
            centers,
            np.asarray(self.counts, dtype=np.int64),
            np.asarray(self.widths, dtype=np.float64),
        )

    def periods_array(self) -> np.ndarray:
        """Period of each covered dimension (0: not periodic), for the numba kernels."""
        return np.asarray(self.periods or (0.0,) * len(self.dims), dtype=np.float64)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """Features of one state, shape (n_features,)."""
        out = np.empty(self.n_features)
        dims, centers, counts, widths = self._arrays
        state = np.asarray(state, dtype=np.float64)
        if self.additive:
            rbf_sum_into(state, dims, centers, counts, widths, self.periods_array(),
                         self.normalized, out)
        elif self.periods:
            rbf_periodic_into(state, dims, centers, counts, widths, self.periods_array(),
                              self.normalized, out)
        else:
            rbf_into(state, dims, centers, counts, widths, self.normalized, out)
        return out

    def batch(self, states: np.ndarray) -> np.ndarray:
        """Features of many states, shape (n_states, n_features)."""
        states = np.ascontiguousarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.input_size:
            what = "states" if not self.action_size else "state-action rows"
            raise SoaprlError(f"expected {what} of shape (n, {self.input_size}), got {states.shape}")
        out = np.empty((states.shape[0], self.n_features))
        dims, centers, counts, widths = self._arrays
        if self.additive:
            for r in range(states.shape[0]):
                rbf_sum_into(states[r], dims, centers, counts, widths, self.periods_array(),
                             self.normalized, out[r])
        elif self.periods:
            rbf_periodic_batch_into(states, dims, centers, counts, widths, self.periods_array(),
                                    self.normalized, out)
        else:
            rbf_batch_into(states, dims, centers, counts, widths, self.normalized, out)
        return out

    def summed(self, states: np.ndarray) -> np.ndarray:
        """Phi(zeta): the features summed over the states of one trajectory."""
        if len(states) == 0:
            return np.zeros(self.n_features)
        return self.batch(states).sum(axis=0)

    @property
    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        cached = self.__dict__.get("_kernel_cache")
        if cached is None:
            cached = self.kernel_arrays()
            object.__setattr__(self, "_kernel_cache", cached)
        return cached

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (round-trips through `from_dict`)."""
        out: dict[str, Any] = {
            "kind": SPEC_KIND,
            "dims": list(self.dims),
            "centers": [list(c) for c in self.centers],
            "widths": list(self.widths),
            "state_size": self.state_size,
            "normalized": self.normalized,
            "names": list(self.names),
        }
        if self.periods:  # only then: older files and their hashes stay as they were
            out["periods"] = list(self.periods)
        if self.additive:
            out["additive"] = True
        if self.action_size:
            out["action_size"] = self.action_size
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RBFSpec:
        """Inverse of `to_dict`; a malformed dict raises [`SoaprlError`][soaprl.errors.SoaprlError]."""
        try:
            if data.get("kind", SPEC_KIND) != SPEC_KIND:
                raise SoaprlError(f"unknown feature spec kind {data.get('kind')!r}")
            return cls(
                tuple(int(d) for d in data["dims"]),
                tuple(tuple(float(v) for v in c) for c in data["centers"]),
                tuple(float(w) for w in data["widths"]),
                int(data["state_size"]),
                bool(data.get("normalized", True)),
                tuple(str(n) for n in data.get("names", ())),
                tuple(float(p) for p in data.get("periods", ())),
                _flag(data.get("additive", False)),
                int(data.get("action_size", 0)),
            )
        except (KeyError, TypeError, AttributeError, ValueError) as exc:
            raise SoaprlError(f"malformed feature spec: {exc}") from None

    def to_json(self) -> str:
        """The spec as a JSON string."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_json(cls, text: str) -> RBFSpec:
        """Parse a spec written by `to_json`."""
        return cls.from_dict(json.loads(text))

    def same_as(self, other: RBFSpec) -> bool:
        """True when both specs produce identical features."""
        return self.to_dict() == other.to_dict()


def features_input(spec: RBFSpec, states: np.ndarray, actions: np.ndarray | None = None
                   ) -> np.ndarray:
    """What ``spec`` reads for these steps: the states, or [state, action] rows when the spec
    has action entries (``actions`` in the policy's [-1, 1] units, one row per state)."""
    states = np.asarray(states, dtype=np.float64)
    if not spec.action_size:
        return states
    if actions is None:
        raise SoaprlError("these reward features read the action too; give the actions taken")
    actions = np.asarray(actions, dtype=np.float64).reshape(len(states), -1)
    if actions.shape[1] != spec.action_size:
        raise SoaprlError(f"the reward features read {spec.action_size} action entries, the "
                          f"episode has {actions.shape[1]}")
    return np.hstack([states.reshape(len(states), -1), actions])


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise SoaprlError(f"malformed feature spec: additive must be true or false, got {value!r}")
    return value


@njit(cache=True, inline="always")
def _tensor_product(g, counts, n_dims, out):  # noqa: ANN001
    # Row-major tensor product of the rows of g: out[k] = prod_i g[i, idx_i(k)], expanded in
    # place from the last entry down so no scratch array is needed.
    out[0] = 1.0
    size = 1
    for i in range(n_dims):
        n = counts[i]
        for k in range(size - 1, -1, -1):
            base = out[k]
            for c in range(n - 1, -1, -1):
                out[k * n + c] = base * g[i, c]
        size *= n


@njit(cache=True)
def rbf_into(state, dims, centers, counts, widths, normalized, out):  # noqa: ANN001
    """Separable tensor-product RBF features of ``state`` written into ``out``."""
    n_dims = dims.shape[0]
    n_max = centers.shape[1]
    g = np.empty((n_dims, n_max))
    for i in range(n_dims):
        s = state[dims[i]]
        total = 0.0
        for c in range(counts[i]):
            z = (s - centers[i, c]) / widths[i]
            v = np.exp(-0.5 * z * z)
            g[i, c] = v
            total += v
        if normalized:
            if total <= 0.0:  # far outside the grid: fall back to the nearest center
                best = 0
                for c in range(counts[i]):
                    if abs(s - centers[i, c]) < abs(s - centers[i, best]):
                        best = c
                for c in range(counts[i]):
                    g[i, c] = 1.0 if c == best else 0.0
            else:
                for c in range(counts[i]):
                    g[i, c] /= total
    _tensor_product(g, counts, n_dims, out)


@njit(cache=True)
def rbf_batch_into(states, dims, centers, counts, widths, normalized, out):  # noqa: ANN001
    """`rbf_into` for every row of ``states``."""
    for r in range(states.shape[0]):
        rbf_into(states[r], dims, centers, counts, widths, normalized, out[r])


@njit(cache=True)
def rbf_periodic_into(state, dims, centers, counts, widths, periods, normalized, out):  # noqa: ANN001
    """`rbf_into` where dimension i wraps with period ``periods[i]`` (0: it does not).

    The distance to a center of a wrapping dimension is to its nearest image,
    d - P round(d / P); non-wrapping dimensions are computed as in `rbf_into`.
    """
    n_dims = dims.shape[0]
    n_max = centers.shape[1]
    g = np.empty((n_dims, n_max))
    for i in range(n_dims):
        s = state[dims[i]]
        p = periods[i]
        total = 0.0
        for c in range(counts[i]):
            d = s - centers[i, c]
            if p > 0.0:
                d -= p * np.floor(d / p + 0.5)
            z = d / widths[i]
            v = np.exp(-0.5 * z * z)
            g[i, c] = v
            total += v
        if normalized:
            if total <= 0.0:  # far outside the grid: fall back to the nearest center
                best = 0
                best_d = np.inf
                for c in range(counts[i]):
                    d = s - centers[i, c]
                    if p > 0.0:
                        d -= p * np.floor(d / p + 0.5)
                    if abs(d) < best_d:
                        best, best_d = c, abs(d)
                for c in range(counts[i]):
                    g[i, c] = 1.0 if c == best else 0.0
            else:
                for c in range(counts[i]):
                    g[i, c] /= total
    _tensor_product(g, counts, n_dims, out)


@njit(cache=True)
def rbf_periodic_batch_into(states, dims, centers, counts, widths, periods, normalized, out):  # noqa: ANN001
    """`rbf_periodic_into` for every row of ``states``."""
    for r in range(states.shape[0]):
        rbf_periodic_into(states[r], dims, centers, counts, widths, periods, normalized, out[r])


@njit(cache=True)
def rbf_sum_into(state, dims, centers, counts, widths, periods, normalized, out):  # noqa: ANN001
    """Additive features: dimension i's 1-D Gaussians (normalized to sum 1 / n_dims) in the
    block of ``counts[i]`` entries after dimension i - 1's; ``periods`` as in
    `rbf_periodic_into`."""
    n_dims = dims.shape[0]
    offset = 0
    for i in range(n_dims):
        s = state[dims[i]]
        p = periods[i]
        total = 0.0
        best = 0
        best_d = np.inf
        for c in range(counts[i]):
            d = s - centers[i, c]
            if p > 0.0:
                d -= p * np.floor(d / p + 0.5)
            if abs(d) < best_d:
                best, best_d = c, abs(d)
            z = d / widths[i]
            v = np.exp(-0.5 * z * z)
            out[offset + c] = v
            total += v
        if normalized:
            if total <= 0.0:  # far outside the centres: the nearest one
                for c in range(counts[i]):
                    out[offset + c] = 1.0 / n_dims if c == best else 0.0
            else:
                scale = 1.0 / (total * n_dims)
                for c in range(counts[i]):
                    out[offset + c] *= scale
        offset += counts[i]


@njit(cache=True)
def features_into(state, dims, centers, counts, widths, periods, normalized, additive, out):  # noqa: ANN001
    """The features of either family into ``out`` (the compiled rollouts call this one)."""
    if additive:
        rbf_sum_into(state, dims, centers, counts, widths, periods, normalized, out)
    else:
        rbf_periodic_into(state, dims, centers, counts, widths, periods, normalized, out)


def rbf_reference(spec: RBFSpec, state: np.ndarray) -> np.ndarray:
    """The plain definition: one n-D Gaussian per grid point, then normalize (for tests); for an
    additive spec, each dimension's 1-D Gaussians, normalized to 1 / n_dims, side by side."""
    if spec.additive:
        blocks = []
        for i, d in enumerate(spec.dims):
            one = RBFSpec((d,), (spec.centers[i],), (spec.widths[i],), spec.state_size,
                          spec.normalized, (), (spec.periods[i],) if spec.periods else ())
            block = rbf_reference(one, state)
            blocks.append(block / len(spec.dims) if spec.normalized else block)
        return np.concatenate(blocks)
    grids = np.meshgrid(*[np.asarray(c) for c in spec.centers], indexing="ij")
    points = np.stack([g.reshape(-1) for g in grids], axis=1)
    x = np.asarray(state, dtype=np.float64)[list(spec.dims)]
    d = x - points
    if spec.periods:
        periods = np.asarray(spec.periods)
        wrapped = d - periods * np.floor(d / np.where(periods > 0, periods, 1.0) + 0.5)
        d = np.where(periods > 0, wrapped, d)
    z = d / np.asarray(spec.widths)
    phi = np.exp(-0.5 * np.sum(z * z, axis=1))
    if spec.normalized:
        phi = phi / phi.sum()
    return phi
