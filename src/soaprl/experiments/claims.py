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
from collections.abc import Callable, Mapping, Sequence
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


# --- The teacher as the unit (issue 26) -----------------------------------------------------
#
# Runs of one teacher share its reward and taught policy, so they are not independent samples
# of "SOAP on the cart-pole": the unit is the teacher. Every check is written as one or more
# linear contrasts sum_c k_c x_c > 0 over the curves' per-teacher means (`CONTRASTS`); each is a
# one-sided one-sample t-test over the teachers' values of the contrast (paired: the curves of
# one teacher share its reward and, through the run indices, the RL's random numbers), and a
# check of several contrasts holds when all do (intersection-union: its p is the largest).
# "Similar" and "around x%" are equivalence claims: two one-sided tests (TOST) against the
# margins, so a study too small to tell gives "fails", not "holds".


def teacher_means(values: np.ndarray, teachers: Any) -> tuple[list[int], np.ndarray]:
    """(sorted teacher seeds, each one's mean of ``values``) from per-run values and seeds."""
    values = np.asarray(values, dtype=float)
    seeds = np.asarray(teachers)
    order = sorted({int(s) for s in seeds})
    return order, np.array([values[seeds == s].mean() for s in order])


def contrasts(check: str, args: Mapping[str, Any], lower: bool = False) -> list[dict[str, float]]:
    """The contrasts {curve: coefficient} whose positivity the check claims (see above).

    ``lower``: the measure is one where fewer is better (episodes to the cap), so "a beats b"
    is b - a > 0 and a ratio compares b / a.
    """
    def pair(x: str, kx: float, y: str, ky: float) -> dict[str, float]:
        out: dict[str, float] = {}
        out[x] = out.get(x, 0.0) + kx
        out[y] = out.get(y, 0.0) + ky
        return out

    if check in ("greater", "greater_all"):
        m = float(args.get("margin", 0.0))
        a_list = args["a"] if isinstance(args["a"], list) else [args["a"]]
        b_list = args["b"] if isinstance(args["b"], list) else [args["b"]]
        if lower:  # (1 + m) a < b
            return [pair(b, 1.0, a, -(1.0 + m)) for a in a_list for b in b_list]
        return [pair(a, 1.0, b, -(1.0 + m)) for a in a_list for b in b_list]
    if check == "ratio_between":
        a, b, lo, hi = args["a"], args["b"], float(args["lo"]), float(args["hi"])
        num, den = (b, a) if lower else (a, b)
        return [pair(num, 1.0, den, -lo), pair(den, hi, num, -1.0)]
    if check == "similar":
        a, b, d = args["a"], args["b"], float(args.get("tol", 0.1))
        # |a - b| < d (a + b) / 2, as two one-sided contrasts.
        return [pair(a, 1 + d / 2, b, -(1 - d / 2)), pair(b, 1 + d / 2, a, -(1 - d / 2))]
    raise KeyError(f"no teacher-level form of check {check!r}")


def _one_sided_p(d: np.ndarray) -> float:
    """One-sided one-sample t-test p of mean(d) > 0 (0 / 1 when d is constant)."""
    if d.size < 2 or np.ptp(d) == 0:
        return 0.0 if float(d.mean()) > 0 else 1.0
    return float(stats.ttest_1samp(d, 0.0, alternative="greater").pvalue)


def mean_ci(d: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Two-sided t confidence interval of the mean of ``d``."""
    if d.size < 2 or np.ptp(d) == 0:
        return float(d.mean()), float(d.mean())
    half = float(stats.t.ppf(0.5 + level / 2, d.size - 1) * d.std(ddof=1) / np.sqrt(d.size))
    return float(d.mean()) - half, float(d.mean()) + half


def teacher_test(check: str, args: Mapping[str, Any], by_teacher: Mapping[str, np.ndarray],
                 lower: bool = False, cap: float | None = None) -> dict[str, Any]:
    """One check on per-teacher means: p (largest over its contrasts), CIs and testability.

    ``by_teacher`` maps curve names to arrays of per-teacher means in one teacher order. Not
    testable (``testable`` False, with ``reason``): a curve is missing, or every curve the check
    names has the same constant value for every teacher (all at the cap, say), where no
    measure of that kind can order them.
    """
    try:
        cs = contrasts(check, args, lower)
    except KeyError as exc:
        return {"testable": False, "reason": str(exc), "p": None}
    names = sorted({n for c in cs for n in c})
    missing = [n for n in names if n not in by_teacher]
    if missing:
        return {"testable": False, "reason": f"the study has no curve {missing[0]!r}", "p": None}
    vals = {n: np.asarray(by_teacher[n], dtype=float) for n in names}
    flat = np.concatenate(list(vals.values()))
    if np.ptp(flat) == 0:
        at = "at the cap" if cap is not None and float(flat[0]) == cap else f"at {flat[0]:g}"
        return {"testable": False, "p": None,
                "reason": f"every teacher's value of {', '.join(names)} is the same ({at}): "
                          "this measure cannot order them"}
    ps = [_one_sided_p(sum(k * vals[n] for n, k in c.items())) for c in cs]
    a_name = args["a"][0] if isinstance(args.get("a"), list) else args.get("a")
    b_name = args["b"][0] if isinstance(args.get("b"), list) else args.get("b")
    diff = vals[a_name] - vals[b_name]
    lo, hi = mean_ci(diff)
    return {
        "testable": True, "p": float(max(ps)), "p_contrasts": ps, "teachers": int(flat.size // len(names)),
        "means": {n: float(v.mean()) for n, v in vals.items()},
        "diff": float(diff.mean()), "diff_ci95": [lo, hi],
        "ratio": float(vals[a_name].mean() / vals[b_name].mean()) if vals[b_name].mean() else None,
    }


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (same order as given): controls the family-wise error."""
    p = np.asarray(pvalues, dtype=float)
    order = np.argsort(p, kind="stable")
    m = p.size
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return adjusted.tolist()
