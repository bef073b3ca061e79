"""Figures and `report.md` from a sweep's results: final performance tables and claim checks."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.experiments.claims import evaluate_claim
from soaprl.experiments.figures import CurveData, plot_curves
from soaprl.experiments.sweep import CurveResult, ExperimentResult


def final_window(episodes: int) -> int:
    """Episodes averaged for the final performance: the last 100 (the last 10% if fewer)."""
    return min(100, max(1, episodes // 10))


def curve_name(c: CurveResult) -> str:
    """Key of a curve within its figure, as claims name it (``soap``, ``soap-reuse``)."""
    return c.curve.reward + ("-reuse" if c.curve.reuse else "")


def final_per_run(c: CurveResult) -> np.ndarray:
    """Each run's mean steps balanced over the final window."""
    return c.steps[:, -final_window(c.steps.shape[1]):].mean(axis=1)


def final_performance(c: CurveResult) -> tuple[float, float]:
    """Mean and std over runs of each run's mean over the final window."""
    per_run = final_per_run(c)
    return float(per_run.mean()), float(per_run.std())


def summarize(result: ExperimentResult) -> dict[str, Any]:
    """Final performances, % of the baseline's, and claim verdicts of one experiment."""
    finals = {curve_name(c): final_performance(c) for c in result.curves}
    base = finals.get("baseline", (float("nan"), 0.0))[0]
    curves = []
    for c in result.curves:
        mean, std = finals[curve_name(c)]
        curves.append({
            "name": curve_name(c), "label": c.curve.label, "scenario": c.curve.scenario,
            "final_mean": mean, "final_std": std,
            "pct_of_baseline": 100 * mean / base if base and np.isfinite(base) else None,
            "runs": int(c.steps.shape[0]),
            "eval_solved_runs": int(np.sum(c.eval_steps[:, -1] >= 5000)) if c.eval_steps.size else None,
        })
    per_run = {curve_name(c): final_per_run(c) for c in result.curves}
    claims = []
    for claim in result.config.claims:
        ok, detail = evaluate_claim(claim.check, claim.args, per_run)
        claims.append({"text": claim.text, "reproduced": bool(ok), "detail": detail})
    return {
        "name": result.config.name, "figure": result.config.figure, "title": result.config.title,
        "window": final_window(result.curves[0].steps.shape[1]), "curves": curves, "claims": claims,
    }


def write_report(
    results: Sequence[ExperimentResult], out: Path, *, title: str, seconds: float, backend: str,
    ylabel: str = "steps balanced", stats: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write one figure per experiment (PNG, SVG), `report.md` and `summary.json` into ``out``."""
    from soaprl import __version__

    out.mkdir(parents=True, exist_ok=True)
    summaries, lines = [], [f"# {title}", ""]
    first = results[0].config
    lines += [
        f"soaprl {__version__}; {len(results)} figure(s); teacher `{first.teaching.teacher}` with seeds "
        f"{list(first.teaching.seeds)}; {first.rl.runs} runs x {first.rl.episodes} episodes per curve "
        f"(runs spread evenly over the teacher seeds); policy search `{first.rl.method}`; "
        f"backend `{backend}`; wall time of this invocation {seconds:.0f} s"
        + (f" ({stats['ran']} jobs ran now, {stats['skipped']} were already done; all "
           f"{stats['ran'] + stats['skipped']} jobs took {stats['all_job_seconds']:.0f} s of compute, "
           "summed over workers)" if stats else "") + ".",
        "",
        "Final performance = mean over runs of each run's mean steps balanced over the last "
        f"{final_window(first.rl.episodes)} episodes (+- std over runs); % is of the baseline "
        "reward's curve from scratch in the same figure. A claim is marked reproduced when the "
        "numbers meet the stated check; \"outperforms\" also needs a one-sided Welch t-test over "
        "the runs' final performances at p < 0.05.",
        "",
    ]
    lines += _teaching_table(results[0])
    for res in results:
        s = summarize(res)
        summaries.append(s)
        stem = out / f"fig{res.config.figure}"
        data = [CurveData(curve_name(c), c.curve.label, c.curve.reward, c.curve.reuse, c.steps)
                for c in res.curves]
        smooth = max(1, res.config.rl.episodes // 50)
        plot_curves(data, stem, title=f"Fig. {res.config.figure}: {res.config.title}", ylabel=ylabel,
                    smooth=smooth, floor=0.0, ceiling=5000.0)
        lines += [f"## Fig. {res.config.figure}: {res.config.title}", "",
                  f"![Fig. {res.config.figure}]({stem.name}.png)", "",
                  "| curve | final steps balanced | % of baseline | mean policy at 5000 at the end |",
                  "|---|---|---|---|"]
        for c in s["curves"]:
            pct = "-" if c["pct_of_baseline"] is None else f"{c['pct_of_baseline']:.0f}%"
            solved = "-" if c["eval_solved_runs"] is None else f"{c['eval_solved_runs']}/{c['runs']}"
            final = f"{c['final_mean']:.0f} +- {c['final_std']:.0f}"
            lines.append(f"| {c['label']} | {final} | {pct} | {solved} |")
        lines += ["", "Claims of the paper (section IV-A):", ""]
        for c in s["claims"]:
            mark = "reproduced" if c["reproduced"] else "NOT reproduced"
            lines.append(f"- **{mark}**: {c['text']} ({c['detail']})")
        lines.append("")
    n_ok = sum(c["reproduced"] for s in summaries for c in s["claims"])
    n_all = sum(len(s["claims"]) for s in summaries)
    lines.insert(2, f"**{n_ok} of {n_all} claims reproduced.**\n")
    (out / "report.md").write_text("\n".join(lines))
    summary = {"kind": "soaprl-reproduction", "soaprl_version": __version__, "title": title,
               "seconds": seconds, "backend": backend, "jobs": stats or {},
               "claims_reproduced": n_ok, "claims": n_all,
               "figures": summaries, "configs": [r.config.to_dict() for r in results]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=float))
    return summary


def _teaching_table(result: ExperimentResult) -> list[str]:
    lines = ["## Teaching stage", "", "| teacher seed | episodes run 1 | episodes run 2 | balanced 5000 |",
             "|---|---|---|---|"]
    for seed, t in sorted(result.teaching.items()):
        eps = t["episodes"]
        solved = "yes" if all(t["solved"]) else "no"
        lines.append(f"| {seed} | {' | '.join(str(e) for e in eps)} | {solved} |")
    return [*lines, ""]
