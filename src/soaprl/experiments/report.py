"""Figures and `report.md` from a sweep's results: both learning curves, tables and claim checks."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.experiments.claims import evaluate_claim_on_curves
from soaprl.experiments.figures import CurveData, plot_curves
from soaprl.experiments.sweep import CurveResult, ExperimentResult
from soaprl.rl.loop import evaluation_points

#: Which learning curve the paper's figures most likely show, and why (said in every report).
PAPER_CURVE_NOTE = (
    "Which curve the paper shows: most likely the **executed** rollouts. Its Fig. 7b is described "
    "as \"the executed episodes were evaluated with both the learned reward function used in the "
    "RL, and the baseline one\"; its x axes count RL episodes with one value per episode (1000 "
    "per run) and no separate evaluation protocol is mentioned; and PoWER's learning curves "
    "(Kober & Peters) plot the returns of the sampled rollouts. The evaluated curve (the search's "
    "mean policy without exploration, every k episodes) is what a policy learned with the reward "
    "does; the executed one also measures how well that mean survives the exploration noise."
)


def final_window(episodes: int) -> int:
    """Episodes averaged for the final performance: the last 100 (the last 10% if fewer)."""
    return min(100, max(1, episodes // 10))


def curve_name(c: CurveResult) -> str:
    """Key of a curve within its figure, as claims name it (``soap``, ``soap-reuse``)."""
    return c.curve.reward + ("-reuse" if c.curve.reuse else "")


def final_per_run(c: CurveResult) -> np.ndarray:
    """Each run's mean steps balanced by the executed rollouts over the final window."""
    return c.steps[:, -final_window(c.steps.shape[1]):].mean(axis=1)


def eval_x(c: CurveResult, eval_every: int) -> np.ndarray:
    """Episodes done before each evaluation of the mean policy (0, k, 2k, ..., episodes)."""
    points = evaluation_points(c.steps.shape[1], eval_every)
    if len(points) != c.eval_steps.shape[1]:
        raise SoaprlError(f"{curve_name(c)}: {c.eval_steps.shape[1]} evaluations stored, "
                          f"eval_every = {eval_every} over {c.steps.shape[1]} episodes makes {len(points)}")
    return np.asarray(points, dtype=float)


def final_per_run_evaluated(c: CurveResult, eval_every: int) -> np.ndarray:
    """Each run's mean steps balanced by the mean policy, evaluated during the final window.

    The evaluations made after at least ``episodes - window`` episodes (with k = 10 and a
    100-episode window: the 11 at episodes 900, 910, ..., 1000).
    """
    episodes = c.steps.shape[1]
    late = eval_x(c, eval_every) >= episodes - final_window(episodes)
    return c.eval_steps[:, late].mean(axis=1)


def final_performance(c: CurveResult) -> tuple[float, float]:
    """Mean and std over runs of each run's executed mean over the final window."""
    per_run = final_per_run(c)
    return float(per_run.mean()), float(per_run.std())


def _pct(value: float, base: float) -> float | None:
    return 100 * value / base if base and np.isfinite(base) else None


def summarize(result: ExperimentResult) -> dict[str, Any]:
    """Final performances on both curves, % of the baseline's, and claim verdicts on both."""
    k = result.config.rl.eval_every
    per_run = {
        "executed": {curve_name(c): final_per_run(c) for c in result.curves},
        "evaluated": {curve_name(c): final_per_run_evaluated(c, k) for c in result.curves},
    }
    base = {kind: float(v["baseline"].mean()) if "baseline" in v else float("nan")
            for kind, v in per_run.items()}
    curves = []
    for c in result.curves:
        name = curve_name(c)
        ex, ev = per_run["executed"][name], per_run["evaluated"][name]
        curves.append({
            "name": name, "label": c.curve.label, "scenario": c.curve.scenario,
            "final_mean": float(ex.mean()), "final_std": float(ex.std()),
            "pct_of_baseline": _pct(float(ex.mean()), base["executed"]),
            "eval_final_mean": float(ev.mean()), "eval_final_std": float(ev.std()),
            "eval_pct_of_baseline": _pct(float(ev.mean()), base["evaluated"]),
            "runs": int(c.steps.shape[0]),
            "eval_solved_runs": int(np.sum(c.eval_steps[:, -1] >= 5000)) if c.eval_steps.size else None,
            # The first evaluation comes before any RL episode: with reuse it is the taught
            # policy itself in this scenario, which tells whether the scenario breaks it.
            "start_solved_runs": int(np.sum(c.eval_steps[:, 0] >= 5000)) if c.eval_steps.size else None,
            "start_mean": float(c.eval_steps[:, 0].mean()) if c.eval_steps.size else None,
        })
    claims = []
    for claim in result.config.claims:
        verdicts = evaluate_claim_on_curves(claim.check, claim.args, per_run)
        claims.append({
            "text": claim.text,
            "reproduced": bool(verdicts["executed"][0]), "detail": verdicts["executed"][1],
            "reproduced_evaluated": bool(verdicts["evaluated"][0]),
            "detail_evaluated": verdicts["evaluated"][1],
        })
    return {
        "name": result.config.name, "figure": result.config.figure, "title": result.config.title,
        "window": final_window(result.curves[0].steps.shape[1]), "eval_every": k,
        "curves": curves, "claims": claims,
    }


def figure_data(res: ExperimentResult) -> tuple[list[CurveData], list[CurveData]]:
    """The executed and the evaluated curves of one experiment, for :func:`plot_curves`."""
    executed = [CurveData(curve_name(c), c.curve.label, c.curve.reward, c.curve.reuse, c.steps)
                for c in res.curves]
    evaluated = [CurveData(curve_name(c), c.curve.label, c.curve.reward, c.curve.reuse, c.eval_steps,
                           x=eval_x(c, res.config.rl.eval_every)) for c in res.curves]
    return executed, evaluated


def write_report(
    results: Sequence[ExperimentResult], out: Path, *, title: str, seconds: float, backend: str,
    ylabel: str = "steps balanced", stats: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write one figure per experiment (PNG, SVG), `report.md` and `summary.json` into ``out``."""
    from soaprl import __version__

    out.mkdir(parents=True, exist_ok=True)
    summaries, lines = [], [f"# {title}", ""]
    first = results[0].config
    criterion = getattr(first.teaching, "criterion", None) or "steps"
    lines += [
        f"soaprl {__version__}; {len(results)} figure(s); teacher `{first.teaching.teacher}` "
        f"(preferences by `{criterion}`) with seeds "
        f"{list(first.teaching.seeds)}; {first.rl.runs} runs x {first.rl.episodes} episodes per curve "
        f"(runs spread evenly over the teacher seeds); policy search `{first.rl.method}`, mean policy "
        f"evaluated every {first.rl.eval_every} episodes; "
        f"backend `{backend}`; wall time of this invocation {seconds:.0f} s"
        + (f" ({stats['ran']} jobs ran now, {stats['skipped']} were already done; all "
           f"{stats['ran'] + stats['skipped']} jobs took {stats['all_job_seconds']:.0f} s of compute, "
           "summed over workers)" if stats else "") + ".",
        "",
        "Two learning curves per run: the **executed** exploration rollouts (one per episode) and "
        f"the **evaluated** mean policy of the search, rolled out without exploration every "
        f"{first.rl.eval_every} episodes. Final performance on the executed curve = mean over runs "
        "of each run's mean steps balanced over the last "
        f"{final_window(first.rl.episodes)} episodes; on the evaluated curve = mean over runs of each "
        "run's mean over the evaluations in that window (+- std over runs). % is of the baseline "
        "reward's curve from scratch in the same figure, on the same kind of curve. A claim is "
        "checked on each curve and marked reproduced when the numbers meet the stated check; "
        "\"outperforms\" also needs a one-sided Welch t-test over the runs' final performances "
        "at p < 0.05.",
        "",
        PAPER_CURVE_NOTE,
        "",
    ]
    lines += _teaching_table(results[0])
    for res in results:
        s = summarize(res)
        summaries.append(s)
        stem = out / f"fig{res.config.figure}"
        executed, evaluated = figure_data(res)
        smooth = max(1, res.config.rl.episodes // 50)
        plot_curves(executed, stem, title=f"Fig. {res.config.figure}: {res.config.title}", ylabel=ylabel,
                    smooth=smooth, floor=0.0, ceiling=5000.0, evaluated=evaluated)
        lines += [f"## Fig. {res.config.figure}: {res.config.title}", "",
                  f"![Fig. {res.config.figure}]({stem.name}.png)", "",
                  "| curve | executed: final steps balanced | % of baseline | evaluated: final steps "
                  "balanced | % of baseline | mean policy at 5000 at the end |",
                  "|---|---|---|---|---|---|"]
        for c in s["curves"]:
            pct = "-" if c["pct_of_baseline"] is None else f"{c['pct_of_baseline']:.0f}%"
            epct = "-" if c["eval_pct_of_baseline"] is None else f"{c['eval_pct_of_baseline']:.0f}%"
            solved = "-" if c["eval_solved_runs"] is None else f"{c['eval_solved_runs']}/{c['runs']}"
            final = f"{c['final_mean']:.0f} +- {c['final_std']:.0f}"
            efinal = f"{c['eval_final_mean']:.0f} +- {c['eval_final_std']:.0f}"
            lines.append(f"| {c['label']} | {final} | {pct} | {efinal} | {epct} | {solved} |")
        reused = [c for c in s["curves"] if c["name"].endswith("-reuse") and c["start_mean"] is not None]
        if reused:
            c = reused[0]
            still = c["start_solved_runs"]
            lines += ["", f"The taught policy itself (the evaluation before any RL episode of the reuse "
                      f"curves) balances {c['start_mean']:.0f} steps on average here and the full 5000 "
                      f"in {still} of {c['runs']} runs"
                      + (": **the taught policy still balances in this scenario**, so the reuse curves "
                         "start at the cap." if 2 * still > c["runs"] else ".")]
        lines += ["", "Claims of the paper (section IV-A), on the executed / the evaluated curve:", ""]
        for c in s["claims"]:
            lines.append(f"- **{_mark(c['reproduced'])} / {_mark(c['reproduced_evaluated'])}**: "
                         f"{c['text']} (executed: {c['detail']}; evaluated: {c['detail_evaluated']})")
        lines.append("")
    n_ok = sum(c["reproduced"] for s in summaries for c in s["claims"])
    n_eval = sum(c["reproduced_evaluated"] for s in summaries for c in s["claims"])
    n_all = sum(len(s["claims"]) for s in summaries)
    lines.insert(2, f"**{n_ok} of {n_all} claims reproduced on the executed rollouts, {n_eval} of "
                    f"{n_all} on the evaluated mean policy.**\n")
    (out / "report.md").write_text("\n".join(lines))
    summary = {"kind": "soaprl-reproduction", "soaprl_version": __version__, "title": title,
               "seconds": seconds, "backend": backend, "jobs": stats or {},
               "claims_reproduced": n_ok, "claims_reproduced_evaluated": n_eval, "claims": n_all,
               "figures": summaries, "configs": [r.config.to_dict() for r in results]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=float))
    return summary


def _mark(ok: bool) -> str:
    return "reproduced" if ok else "NOT reproduced"


def _teaching_table(result: ExperimentResult) -> list[str]:
    lines = ["## Teaching stage", "",
             "REIRL / REIRLp: is the primal feasible (experts within epsilon of the samples' hull; "
             "docs/objectives.md), and the effective sample size of the sample weights at the end of "
             "the ascent (1 = collapsed onto one sample) after how many iterations.", "",
             "| teacher seed | episodes run 1 | episodes run 2 | balanced 5000 | REIRL | REIRLp |",
             "|---|---|---|---|---|---|"]
    for seed, t in sorted(result.teaching.items()):
        eps = t["episodes"]
        solved = "yes" if all(t["solved"]) else "no"
        diag = t.get("reward_diagnostics") or {}
        cells = [_diagnostics_cell(diag.get(name)) for name in ("reirl", "reirlp")]
        lines.append(f"| {seed} | {' | '.join(str(e) for e in eps)} | {solved} | {' | '.join(cells)} |")
    return [*lines, ""]


def _diagnostics_cell(d: Any) -> str:
    if not isinstance(d, dict):
        return "-"
    feasible = {True: "feasible", False: "infeasible"}.get(d.get("primal_feasible"), "?")
    return (f"{feasible}, ESS {d.get('effective_samples', float('nan')):.2f} of {d.get('n_samples')}, "
            f"{d.get('iterations')} it.")
