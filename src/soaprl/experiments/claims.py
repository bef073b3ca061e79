"""Checks of the paper's qualitative claims against measured performances, under several measures.

Each check takes each curve's performance by curve name (``soap``, ``reirlp-reuse``,
``baseline`` ...) and returns whether the claim holds and the numbers that decided it. A
performance is either the per-run values (an array) or a single number. With per-run
values, "a outperforms b" also needs the difference to be significant: a one-sided Welch
t-test at `ALPHA`, so that two curves within noise of each other do not count as one
beating the other. No margin is added unless the paper states one.

Every RL run has two learning curves, the executed exploration rollouts and the mean policy
evaluated without exploration; `evaluate_claim_on_curves` checks a claim on each, so a
verdict that holds on one and not the other is visible.

**Measures** (`MEASURES`, per run by `measure_per_run`): what "performance" a
claim compares. ``final``: the mean over the final window (the last 100 episodes);
``auc``, ``auc100``, ``auc250``: the area under the curve over the whole run or over the
first 100 / 250 episodes, divided by its length (a mean level, in the curve's units);
``to_cap``: the episodes until the curve first reaches the step cap (fewer is better; a run
that never reaches it is censored at ``episodes + 1``). A claim names the measure its words
point to (``Claim.measure``); reports show every claim under every measure.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

Finals = Mapping[str, Any]
Check = Callable[..., tuple[bool, str]]
#: Significance level of the one-sided tests behind "outperforms".
ALPHA = 0.05


@dataclass(frozen=True)
class Measure:
    """One way to reduce a learning curve to a number per run."""

    name: str
    """Key (``final``, ``auc``, ``auc100``, ``auc250``, ``to_cap``)."""
    label: str
    """How reports name it."""
    lower_is_better: bool = False
    """True for episodes-to-the-cap: a smaller value is the better performance."""


#: Every measure, in the order reports show them.
MEASURES: dict[str, Measure] = {m.name: m for m in (
    Measure("final", "final window"),
    Measure("auc", "AUC, whole run"),
    Measure("auc100", "AUC, first 100 episodes"),
    Measure("auc250", "AUC, first 250 episodes"),
    Measure("to_cap", "episodes to the cap", lower_is_better=True),
)}


def _first_n(horizon: str) -> int | None:
    return int(horizon[3:]) if horizon.startswith("auc") and horizon != "auc" else None


def measure_per_run(values: np.ndarray, x: np.ndarray, measure: str, *, episodes: int,
                    window: int, cap: float) -> np.ndarray:
    """Each run's value of ``measure`` from its curve ``values`` (runs, points) at episodes ``x``.

    ``x`` is the episode of each point: 1..episodes for the executed rollouts, the episodes
    done before each evaluation (0, k, 2k, ...) for the mean policy. ``final`` averages the
    points with x > episodes - window (executed) or x >= episodes - window (evaluated: the
    evaluation after exactly that many episodes is in the window too); AUC is the trapezoid
    area over [x_0, min(n, x_last)] divided by its width (for one value per episode: the plain
    mean); ``to_cap`` is the first x whose value reaches ``cap`` (censored at episodes + 1).
    """
    v = np.asarray(values, dtype=float)
    x = np.asarray(x, dtype=float)
    if measure not in MEASURES:
        raise KeyError(f"unknown measure {measure!r}; choose from {', '.join(MEASURES)}")
    per_episode = x.size > 1 and x[0] >= 1
    if measure == "final":
        start = episodes - window
        late = x > start if per_episode else x >= start
        return v[:, late].mean(axis=1)
    if measure == "to_cap":
        reached = v >= cap
        first = np.where(reached.any(axis=1), x[np.argmax(reached, axis=1)], episodes + 1.0)
        return first.astype(float)
    n = _first_n(measure) or episodes
    keep = x <= n
    if per_episode:
        return v[:, keep].mean(axis=1)
    xs, vs = x[keep], v[:, keep]
    if xs.size < 2:
        return vs[:, 0].copy()
    area = np.sum((vs[:, 1:] + vs[:, :-1]) * np.diff(xs) / 2.0, axis=1)
    return area / (xs[-1] - xs[0])


def _get(finals: Finals, name: str) -> np.ndarray:
    if name not in finals:
        raise KeyError(f"claim refers to curve {name!r}, which the experiment does not have")
    return np.atleast_1d(np.asarray(finals[name], dtype=float))


def _welch_greater(va: np.ndarray, vb: np.ndarray) -> float:
    """One-sided Welch p-value of mean(va) > mean(vb) (0 or 1 when both are constant)."""
    if np.ptp(va) == 0 and np.ptp(vb) == 0:
        return 0.0 if va[0] > vb[0] else 1.0
    # One sample constant and the other nearly so (every run at the 5000-step cap) makes
    # scipy warn about precision; the p-value it returns is still the right verdict.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(stats.ttest_ind(va, vb, equal_var=False, alternative="greater").pvalue)


def greater(finals: Finals, a: str, b: str, margin: float = 0.0,
            lower: bool = False) -> tuple[bool, str]:
    """a outperforms b by ``margin``, significantly when per-run values are given.

    mean(a) > (1 + margin) mean(b); with ``lower`` (a measure where fewer is better, the
    episodes to the cap) (1 + margin) mean(a) < mean(b).
    """
    va, vb = _get(finals, a), _get(finals, b)
    fa, fb = float(va.mean()), float(vb.mean())
    if lower:
        better, worse = vb, (1.0 + margin) * va
        need = f" (fewer is better{f'; needs < {1 / (1 + margin):.2f}x' if margin else ''})"
    else:
        better, worse = va, (1.0 + margin) * vb
        need = f" (needs > {1 + margin:.2f}x)" if margin else ""
    ok = float(better.mean()) > float(worse.mean())
    detail = f"{a} {fa:.0f} vs {b} {fb:.0f}" + need
    if va.size > 1 and vb.size > 1:
        p = _welch_greater(better, worse)
        ok = ok and p < ALPHA
        detail += f", one-sided Welch p = {p:.3g}"
    return ok, detail


def greater_all(finals: Finals, a: list[str], b: list[str], margin: float = 0.0,
                lower: bool = False) -> tuple[bool, str]:
    """Every curve of ``a`` beats every curve of ``b`` by ``margin``."""
    results = [greater(finals, x, y, margin, lower) for x in a for y in b]
    return all(r[0] for r in results), "; ".join(r[1] for r in results)


def ratio_between(finals: Finals, a: str, b: str, lo: float, hi: float,
                  lower: bool = False) -> tuple[bool, str]:
    """lo <= a's performance relative to b's <= hi: mean(a) / mean(b), or mean(b) / mean(a)
    with ``lower`` (a curve that needs twice the episodes is at 50%)."""
    fa, fb = float(_get(finals, a).mean()), float(_get(finals, b).mean())
    num, den = (fb, fa) if lower else (fa, fb)
    ratio = num / den if den else float("inf")
    return lo <= ratio <= hi, f"{a}/{b} = {100 * ratio:.0f}% (claim: {100 * lo:.0f}-{100 * hi:.0f}%)"


def similar(finals: Finals, a: str, b: str, tol: float = 0.1, lower: bool = False) -> tuple[bool, str]:
    """|mean(a) - mean(b)| <= tol * max(mean(a), mean(b)) (symmetric: ``lower`` changes nothing)."""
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


def evaluate_claim(check: str, args: dict[str, Any], finals: Finals,
                   lower: bool = False) -> tuple[bool, str]:
    """Run the named check; a claim about a missing curve is reported as not reproduced.

    ``lower``: the values are of a measure where fewer is better (`Measure`).
    """
    try:
        return CHECKS[check](finals, **args, lower=lower)
    except KeyError as exc:
        return False, str(exc)


#: The two learning curves of every RL run, in the order reports show them.
CURVE_KINDS = ("executed", "evaluated")


def evaluate_claim_on_curves(
    check: str, args: dict[str, Any], finals_by_kind: Mapping[str, Finals], lower: bool = False
) -> dict[str, tuple[bool, str]]:
    """The claim checked on each learning curve: ``{"executed": (ok, detail), ...}``."""
    return {kind: evaluate_claim(check, args, finals, lower) for kind, finals in finals_by_kind.items()}
