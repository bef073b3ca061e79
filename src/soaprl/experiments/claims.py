"""Checks of the paper's qualitative claims against measured final performances.

Each check takes each curve's final performance by curve name (``soap``, ``reirlp-reuse``,
``baseline`` ...) and returns whether the claim holds and the numbers that decided it. A
final performance is either the per-run values (an array) or a single number. With per-run
values, "a outperforms b" also needs the difference to be significant: a one-sided Welch
t-test at :data:`ALPHA`, so that two curves within noise of each other do not count as one
beating the other.

Every RL run has two learning curves, the executed exploration rollouts and the mean policy
evaluated without exploration; :func:`evaluate_claim_on_curves` checks a claim on each, so a
verdict that holds on one and not the other is visible.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from scipy import stats

Finals = Mapping[str, Any]
Check = Callable[..., tuple[bool, str]]
#: Significance level of the one-sided tests behind "outperforms".
ALPHA = 0.05


def _get(finals: Finals, name: str) -> np.ndarray:
    if name not in finals:
        raise KeyError(f"claim refers to curve {name!r}, which the experiment does not have")
    return np.atleast_1d(np.asarray(finals[name], dtype=float))


def greater(finals: Finals, a: str, b: str, margin: float = 0.0) -> tuple[bool, str]:
    """mean(a) > (1 + margin) mean(b), significantly when per-run values are given."""
    va, vb = _get(finals, a), _get(finals, b)
    fa, fb = float(va.mean()), float(vb.mean())
    ok = fa > (1.0 + margin) * fb
    detail = f"{a} {fa:.0f} vs {b} {fb:.0f}" + (f" (needs > {1 + margin:.2f}x)" if margin else "")
    if va.size > 1 and vb.size > 1:
        scaled = (1.0 + margin) * vb
        if np.ptp(va) == 0 and np.ptp(scaled) == 0:
            p = 0.0 if va[0] > scaled[0] else 1.0
        else:
            # One sample constant and the other nearly so (every run at the 5000-step cap) makes
            # scipy warn about precision; the p-value it returns is still the right verdict.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                p = float(stats.ttest_ind(va, scaled, equal_var=False, alternative="greater").pvalue)
        ok = ok and p < ALPHA
        detail += f", one-sided Welch p = {p:.3g}"
    return ok, detail


def greater_all(finals: Finals, a: list[str], b: list[str], margin: float = 0.0) -> tuple[bool, str]:
    """Every curve of ``a`` beats every curve of ``b`` by ``margin``."""
    results = [greater(finals, x, y, margin) for x in a for y in b]
    return all(r[0] for r in results), "; ".join(r[1] for r in results)


def ratio_between(finals: Finals, a: str, b: str, lo: float, hi: float) -> tuple[bool, str]:
    """lo <= mean(a) / mean(b) <= hi."""
    fa, fb = float(_get(finals, a).mean()), float(_get(finals, b).mean())
    ratio = fa / fb if fb else float("inf")
    return lo <= ratio <= hi, f"{a}/{b} = {100 * ratio:.0f}% (claim: {100 * lo:.0f}-{100 * hi:.0f}%)"


def similar(finals: Finals, a: str, b: str, tol: float = 0.1) -> tuple[bool, str]:
    """|mean(a) - mean(b)| <= tol * max(mean(a), mean(b))."""
    fa, fb = float(_get(finals, a).mean()), float(_get(finals, b).mean())
    rel = abs(fa - fb) / max(abs(fa), abs(fb), 1e-12)
    detail = f"{a} {fa:.0f} vs {b} {fb:.0f}: differ by {100 * rel:.0f}% (claim: <= {100 * tol:.0f}%)"
    return rel <= tol, detail


CHECKS: dict[str, Check] = {
    "greater": greater,
    "greater_all": greater_all,
    "ratio_between": ratio_between,
    "similar": similar,
}


def evaluate_claim(check: str, args: dict[str, Any], finals: Finals) -> tuple[bool, str]:
    """Run the named check; a claim about a missing curve is reported as not reproduced."""
    try:
        return CHECKS[check](finals, **args)
    except KeyError as exc:
        return False, str(exc)


#: The two learning curves of every RL run, in the order reports show them.
CURVE_KINDS = ("executed", "evaluated")


def evaluate_claim_on_curves(
    check: str, args: dict[str, Any], finals_by_kind: Mapping[str, Finals]
) -> dict[str, tuple[bool, str]]:
    """The claim checked on each learning curve: ``{"executed": (ok, detail), ...}``."""
    return {kind: evaluate_claim(check, args, finals) for kind, finals in finals_by_kind.items()}
