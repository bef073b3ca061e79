"""Checks of the paper's qualitative claims against measured final performances.

Each check takes the final performance of each curve (mean over runs of the mean over the
last episodes) by curve name (``soap``, ``reirlp-reuse``, ``baseline`` ...) and returns
whether the claim holds and the numbers that decided it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

Finals = Mapping[str, float]
Check = Callable[..., tuple[bool, str]]


def _get(finals: Finals, name: str) -> float:
    if name not in finals:
        raise KeyError(f"claim refers to curve {name!r}, which the experiment does not have")
    return float(finals[name])


def greater(finals: Finals, a: str, b: str, margin: float = 0.0) -> tuple[bool, str]:
    """final(a) > (1 + margin) final(b)."""
    fa, fb = _get(finals, a), _get(finals, b)
    ok = fa > (1.0 + margin) * fb
    return ok, f"{a} {fa:.0f} vs {b} {fb:.0f}" + (f" (needs > {1 + margin:.2f}x)" if margin else "")


def greater_all(finals: Finals, a: list[str], b: list[str], margin: float = 0.0) -> tuple[bool, str]:
    """Every curve of ``a`` beats every curve of ``b`` by ``margin``."""
    results = [greater(finals, x, y, margin) for x in a for y in b]
    return all(r[0] for r in results), "; ".join(r[1] for r in results)


def ratio_between(finals: Finals, a: str, b: str, lo: float, hi: float) -> tuple[bool, str]:
    """lo <= final(a) / final(b) <= hi."""
    fa, fb = _get(finals, a), _get(finals, b)
    ratio = fa / fb if fb else float("inf")
    return lo <= ratio <= hi, f"{a}/{b} = {100 * ratio:.0f}% (claim: {100 * lo:.0f}-{100 * hi:.0f}%)"


def similar(finals: Finals, a: str, b: str, tol: float = 0.1) -> tuple[bool, str]:
    """|final(a) - final(b)| <= tol * max(final(a), final(b))."""
    fa, fb = _get(finals, a), _get(finals, b)
    rel = abs(fa - fb) / max(fa, fb, 1e-12)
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
