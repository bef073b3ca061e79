"""Figures and `report.md` from a sweep's results: both learning curves, tables and claim checks."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.experiments.claims import (
    ALPHA,
    MEASURES,
    evaluate_claim_on_curves,
    holm,
    measure_per_run,
    teacher_means,
    teacher_test,
)
from soaprl.experiments.figures import CurveData, plot_curves
from soaprl.experiments.sweep import CurveResult, ExperimentResult
from soaprl.rl.loop import evaluation_points

#: Which learning curve the paper's figures most likely show, and why (said in every report).
PAPER_CURVE_NOTE = (
    "Which curve the paper shows: most likely the **executed** rollouts. Its Fig. 7b is described "
    "as \"the executed episodes were evaluated with both the learned reward function used in the "
    "RL, and the baseline one\"; its x axes count RL episodes with one value per episode (1000 "
    "per run on the cart-pole, 100 on the arm) and no separate evaluation protocol is mentioned. "
    "The paper never names its RL algorithm: PoWER is soaprl's choice (its learning curves, Kober "
    "& Peters, plot the sampled rollouts), not evidence of what the paper plots. The evaluated "
    "curve (the search's mean policy without exploration, every k episodes) is what a policy "
    "learned with the reward "
    "does; the executed one also measures how well that mean survives the exploration noise."
)


#: The cart-pole's step cap: "reaches the cap" and "balanced 5000" mean this many steps.
STEP_CAP = 5000.0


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


def measures_per_run(c: CurveResult, eval_every: int, runs: np.ndarray | None = None,
                     ) -> dict[str, dict[str, np.ndarray]]:
    """``{measure: {"executed": per-run values, "evaluated": per-run values}}`` of one curve.

    ``runs`` (a boolean or index array) keeps a subset of the runs (one teacher's). The
    final-window measure equals `final_per_run` / `final_per_run_evaluated`.
    """
    episodes = c.steps.shape[1]
    window = final_window(episodes)
    sel = slice(None) if runs is None else runs
    curves = {"executed": (c.steps[sel], np.arange(1, episodes + 1, dtype=float)),
              "evaluated": (c.eval_steps[sel], eval_x(c, eval_every))}
    return {m: {kind: measure_per_run(v, x, m, episodes=episodes, window=window, cap=STEP_CAP)
                for kind, (v, x) in curves.items()} for m in MEASURES}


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
            "eval_solved_runs": int(np.sum(c.eval_steps[:, -1] >= STEP_CAP)) if c.eval_steps.size else None,
            # The first evaluation comes before any RL episode: with reuse it is the taught
            # policy itself in this scenario, which tells whether the scenario breaks it.
            "start_solved_runs": int(np.sum(c.eval_steps[:, 0] >= STEP_CAP)) if c.eval_steps.size else None,
            "start_mean": float(c.eval_steps[:, 0].mean()) if c.eval_steps.size else None,
            "measures": {m: {kind: float(v.mean()) for kind, v in by_kind.items()}
                         for m, by_kind in measures_per_run(c, k).items()},
        })
    claims = [_claim_verdicts(claim, result, k) for claim in result.config.claims]
    by_teacher = _per_teacher(result, k)
    return {
        "name": result.config.name, "figure": result.config.figure, "title": result.config.title,
        "window": final_window(result.curves[0].steps.shape[1]), "eval_every": k,
        "curves": curves, "claims": claims, "per_teacher": by_teacher,
        "variant_of": result.config.variant_of,
        "teacher_claims": teacher_claims(result, k),
    }


#: Two learned rewards whose weights have at least this cosine for a teacher are the same reward.
SAME_REWARD_COSINE = 0.99


def reward_cosine(teaching: dict[str, Any], a: str, b: str) -> float | None:
    """Cosine of two learned rewards of one teaching stage: recorded (``cosines``) or from disk."""
    recorded = teaching.get("cosines") or {}
    if f"{a}|{b}" in recorded or f"{b}|{a}" in recorded:
        return recorded.get(f"{a}|{b}", recorded.get(f"{b}|{a}"))
    return _reirl_cosine(teaching, (a, b))


def _same_rewards(result: ExperimentResult, names: list[str]) -> str | None:
    """Why a comparison of these curves cannot test anything: two of them are one reward."""
    curves = {curve_name(c): c.curve for c in result.curves}
    for i, x in enumerate(names):
        for y in names[i + 1:]:
            cx, cy = curves.get(x), curves.get(y)
            if cx is None or cy is None or cx.reuse != cy.reuse or "baseline" in (cx.reward, cy.reward):
                continue
            cos = [reward_cosine(t, cx.reward, cy.reward) for t in result.teaching.values()]
            same = sum(c is not None and c >= SAME_REWARD_COSINE for c in cos)
            if cos and same == len(cos):
                return (f"{cx.reward} and {cy.reward} are the same reward (weights' cosine >= "
                        f"{SAME_REWARD_COSINE} for {same}/{len(cos)} teachers)")
    return None


def claim_curves(claim: Any) -> list[str]:
    """The curves a claim names (its ``a`` and ``b``), in order, once each."""
    names = []
    for key in ("a", "b"):
        v = claim.args.get(key)
        names += v if isinstance(v, list) else [] if v is None else [v]
    return list(dict.fromkeys(names))


def teacher_claims(result: ExperimentResult, k: int) -> list[dict[str, Any]]:
    """Every claim on per-teacher means, under every measure, on both curves (`teacher_test`).

    A claim comparing two curves whose rewards are one reward for every teacher (REIRL = REIRLp
    on the paper's construction) is not testable, with that reason. Verdicts are set by
    `apply_holm` over the study's family of pointed tests.
    """
    if not result.curves:
        return []
    seeds = result.curves[0].teacher_seeds
    values = {curve_name(c): measures_per_run(c, k) for c in result.curves}
    out = []
    for claim in result.config.claims:
        named = claim_curves(claim)
        same = _same_rewards(result, named)
        tests: dict[str, dict[str, Any]] = {}
        for m, spec in MEASURES.items():
            tests[m] = {}
            for kind in ("executed", "evaluated"):
                by_teacher = {n: teacher_means(v[m][kind], seeds)[1] for n, v in values.items()}
                cap = None if spec.lower_is_better else STEP_CAP
                t = ({"testable": False, "p": None, "reason": same} if same else
                     teacher_test(claim.check, claim.args, by_teacher, spec.lower_is_better, cap))
                tests[m][kind] = t
        out.append({"text": claim.text, "measure": claim.measure, "paper": claim.paper or claim.text,
                    "boularias": any(n.startswith(("reirl-boularias", "reirlp-boularias")) for n in named),
                    "teachers": len(set(seeds)), "tests": tests})
    return out


def is_context(claim: dict[str, Any]) -> bool:
    """A check soaprl adds beside the paper's (``paper`` id starting ``soaprl:``), counted apart."""
    return str(claim.get("paper", "")).startswith("soaprl:")


def apply_holm(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Holm over the family of pointed teacher-level tests of the paper's claims; sets verdicts.

    The family: each check of the paper's claims (not soaprl's variant figures nor its context
    checks), on its pointed measure, executed and evaluated, when testable. Each test gets
    ``p_holm`` and ``verdict`` (``holds`` when p_holm < ALPHA, else ``fails``, or ``not
    testable``); the other measures' tests get uncorrected verdicts (``p_holm`` None), shown
    beside. Returns the family's size and counts.
    """
    family = []
    for s in summaries:
        for c in s.get("teacher_claims", []):
            for m, by_kind in c["tests"].items():
                for t in by_kind.values():
                    t["pointed"] = m == c["measure"]
                    if not t["testable"]:
                        t["verdict"], t["p_holm"] = "not testable", None
                        continue
                    t["p_holm"] = None
                    t["verdict"] = "holds" if t["p"] < ALPHA else "fails"
                    if t["pointed"] and not s.get("variant_of") and not is_context(c):
                        family.append(t)
    for t, p in zip(family, holm([t["p"] for t in family]), strict=True):
        t["p_holm"] = p
        t["verdict"] = "holds" if p < ALPHA else "fails"
    return {"family": len(family), "alpha": ALPHA, "method": "Holm"}


def paper_claim_verdicts(summaries: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's distinct claims on the teacher-level verdicts (after `apply_holm`).

    A paper claim holds on a curve when all its checks hold; it is judged on its Boularias
    checks when it has some and a check on the paper's construction is not testable; it is not
    testable when a check it is judged on is, with that check's reason.
    """
    groups: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        if s.get("variant_of"):
            continue
        for c in s.get("teacher_claims", []):
            if not is_context(c):
                groups.setdefault(f"{s['figure']}:{c['paper']}", []).append(c)
    out = []
    for pid, checks in groups.items():
        paper_checks = [c for c in checks if not c["boularias"]]
        boul = [c for c in checks if c["boularias"]]
        untestable = any(not c["tests"][c["measure"]][k]["testable"] for c in paper_checks
                         for k in ("executed", "evaluated"))
        judged = boul if (boul and untestable) else paper_checks
        row: dict[str, Any] = {"id": pid, "construction": "boularias" if judged is boul else "paper",
                               "checks": [c["text"] for c in judged]}
        for kind in ("executed", "evaluated"):
            tests = [c["tests"][c["measure"]][kind] for c in judged]
            bad = [t for t in tests if t["verdict"] == "not testable"]
            row[kind] = ("not testable" if bad else
                         "holds" if all(t["verdict"] == "holds" for t in tests) else "fails")
            if bad:
                row[f"{kind}_reason"] = bad[0]["reason"]
        out.append(row)
    return out


def _claim_verdicts(claim: Any, result: ExperimentResult, k: int,
                    runs: np.ndarray | None = None) -> dict[str, Any]:
    """One claim under every measure on both curves; the top-level verdict is the pointed one's."""
    values = {name: measures_per_run(c, k, runs) for name, c in
              ((curve_name(c), c) for c in result.curves)}
    by_measure = {}
    for m, spec in MEASURES.items():
        per_kind = {kind: {name: v[m][kind] for name, v in values.items()}
                    for kind in ("executed", "evaluated")}
        verdicts = evaluate_claim_on_curves(claim.check, claim.args, per_kind, spec.lower_is_better)
        by_measure[m] = {kind: {"reproduced": bool(ok), "detail": d} for kind, (ok, d) in verdicts.items()}
    pointed = by_measure[claim.measure]
    return {
        "text": claim.text, "measure": claim.measure, "paper": claim.paper or claim.text,
        "reproduced": pointed["executed"]["reproduced"], "detail": pointed["executed"]["detail"],
        "reproduced_evaluated": pointed["evaluated"]["reproduced"],
        "detail_evaluated": pointed["evaluated"]["detail"],
        "measures": by_measure,
    }


def _per_teacher(result: ExperimentResult, k: int) -> dict[str, Any]:
    """Per teacher seed: each curve's final performances and each claim's pointed verdicts.

    The paper had one teacher; the pooled numbers average over several simulated ones, so the
    breakdown shows whether a pooled verdict holds for each teacher alone.
    """
    out: dict[str, Any] = {}
    seeds = sorted(set(result.curves[0].teacher_seeds)) if result.curves else []
    for seed in seeds:
        runs = np.array([s == seed for s in result.curves[0].teacher_seeds])
        finals = {curve_name(c): {kind: float(v.mean()) for kind, v in
                                  measures_per_run(c, k, runs)["final"].items()}
                  for c in result.curves}
        claims = [_claim_verdicts(claim, result, k, runs) for claim in result.config.claims]
        out[str(seed)] = {
            "runs": int(runs.sum()), "final": finals,
            "claims": [{"reproduced": c["reproduced"], "reproduced_evaluated": c["reproduced_evaluated"]}
                       for c in claims],
        }
    return out


def claim_panels(res: ExperimentResult, stem: Path, ylabel: str, smooth: int) -> Path | None:
    """Draw one row per claim with the curves it compares (`plot_claim_panels`); the PNG's path."""
    from soaprl.experiments.figures import plot_claim_panels

    if not res.config.claims:
        return None
    executed, evaluated = figure_data(res)
    by_name = {c.name: (c, e) for c, e in zip(executed, evaluated, strict=True)}
    panels = []
    for claim in res.config.claims:
        names = [n for n in claim_curves(claim) if n in by_name]
        panels.append((claim.text, [by_name[n][0] for n in names], [by_name[n][1] for n in names]))
    return plot_claim_panels(panels, stem, title=f"Fig. {res.config.figure}: the claims' comparisons",
                             ylabel=ylabel, smooth=smooth)[0]


def figure_data(res: ExperimentResult) -> tuple[list[CurveData], list[CurveData]]:
    """The executed and the evaluated curves of one experiment, for `plot_curves`."""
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
    from soaprl.engine import ENGINE_VERSION

    out.mkdir(parents=True, exist_ok=True)
    summaries, lines = [], [f"# {title}", ""]
    first = results[0].config
    criterion = getattr(first.teaching, "criterion", None) or "steps"
    lines += [
        f"soaprl {__version__}, engine {ENGINE_VERSION}; {len(results)} figure(s); "
        f"teacher `{first.teaching.teacher}` "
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
        "\"outperforms\" also needs a one-sided Welch t-test over the runs' values at p < 0.05, "
        "with no margin unless the paper states one. Each claim is checked under every measure: "
        "the final window; the area under the curve (as a mean level) over the whole run, the first "
        "100 and the first 250 episodes; and the episodes until the curve first reaches the "
        f"{STEP_CAP:.0f}-step cap (fewer is better; a run that never does counts as episodes + 1). "
        "Its verdict is the measure its words point to (marked).",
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
                    smooth=smooth, evaluated=evaluated)
        claim_fig = claim_panels(res, stem.with_name(stem.name + "-claims"), ylabel, smooth)
        lines += [f"## Fig. {res.config.figure}: {res.config.title}", "",
                  f"![Fig. {res.config.figure}]({stem.name}.png)", "",
                  *([f"One panel per comparison a claim makes: [{claim_fig.name}]({claim_fig.name})", ""]
                    if claim_fig else []),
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
        lines += ["", *claims_table(s), "", *teacher_table(s), ""]
    counts = claim_counts(summaries)
    n_ok, n_eval, n_all = counts["checks"]["executed"], counts["checks"]["evaluated"], counts["checks"]["all"]
    family = apply_holm(summaries)
    paper_teacher = paper_claim_verdicts(summaries)
    lines += teacher_level_section(summaries, family, paper_teacher)
    lines.insert(2, headline(counts) + "\n")
    teachers = len(set(results[0].curves[0].teacher_seeds)) if results[0].curves else 0
    if teachers >= 2:
        lines.insert(3, teacher_headline(paper_teacher, family, teachers) + "\n")
    (out / "report.md").write_text("\n".join(lines))
    summary = {"kind": "soaprl-reproduction", "soaprl_version": __version__, "engine": ENGINE_VERSION,
               "title": title,
               "seconds": seconds, "backend": backend, "jobs": stats or {},
               "claims_reproduced": n_ok, "claims_reproduced_evaluated": n_eval, "claims": n_all,
               "claim_counts": counts, "teacher_level": {"family": family, "paper_claims": paper_teacher},
               "figures": summaries, "configs": [r.config.to_dict() for r in results]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=float))
    return summary


def _mark(ok: bool) -> str:
    return "reproduced" if ok else "NOT reproduced"


def _tick(ok: bool) -> str:
    return "yes" if ok else "no"


def claims_table(s: dict[str, Any]) -> list[str]:
    """Every claim of one figure under every measure, executed / evaluated; the pointed one bold."""
    lines = ["Claims of the paper (section IV), each under every measure as **executed / evaluated** "
             "(yes = reproduced). The measure the claim's words point to is marked **[..]**; the "
             "claim's verdict is that one." + (f" This figure is soaprl's variant of Fig. "
                                                f"{s['variant_of']}: its claims are counted apart from "
                                                "the paper's." if s.get("variant_of") else ""), "",
             "| claim | " + " | ".join(m.label for m in MEASURES.values()) + " |",
             "|---|" + "---|" * len(MEASURES)]
    for c in s["claims"]:
        cells = []
        for m, v in c["measures"].items():
            cell = f"{_tick(v['executed']['reproduced'])} / {_tick(v['evaluated']['reproduced'])}"
            cells.append(f"**[{cell}]**" if m == c["measure"] else cell)
        lines.append(f"| {c['text']} | " + " | ".join(cells) + " |")
    lines += ["", "The numbers behind the marked verdicts:", ""]
    for c in s["claims"]:
        lines.append(f"- {c['text']} ({MEASURES[c['measure']].label}): executed: {c['detail']}; "
                     f"evaluated: {c['detail_evaluated']}")
    return lines


def teacher_table(s: dict[str, Any]) -> list[str]:
    """Final performances and the marked verdicts per teacher seed, beside the pooled ones."""
    per = s.get("per_teacher") or {}
    if len(per) < 2:
        return []
    seeds = list(per)
    labels = {c["name"]: c["label"] for c in s["curves"]}
    lines = ["Per teacher (the paper had one teacher; the pooled numbers above average over "
             f"{len(seeds)}): final steps balanced, executed / evaluated, over each teacher's "
             f"{per[seeds[0]]['runs']} runs. The baseline has no teacher: its runs are split the same "
             "way (the same RL run indices), which shows how much a subset of that size varies.", "",
             "| curve | pooled | " + " | ".join(f"teacher {t}" for t in seeds) + " |",
             "|---|---|" + "---|" * len(seeds)]
    for c in s["curves"]:
        finals = [per[t]["final"][c["name"]] for t in seeds]
        cells = [f"{f['executed']:.0f} / {f['evaluated']:.0f}" for f in finals]
        lines.append(f"| {labels[c['name']]} | {c['final_mean']:.0f} / {c['eval_final_mean']:.0f} | "
                     + " | ".join(cells) + " |")
    lines += ["", "| claim (marked measure) | pooled | " + " | ".join(f"teacher {t}" for t in seeds)
              + " |", "|---|---|" + "---|" * len(seeds)]
    for i, c in enumerate(s["claims"]):
        cells = [f"{_tick(per[t]['claims'][i]['reproduced'])} / "
                 f"{_tick(per[t]['claims'][i]['reproduced_evaluated'])}" for t in seeds]
        lines.append(f"| {c['text']} | {_tick(c['reproduced'])} / {_tick(c['reproduced_evaluated'])} | "
                     + " | ".join(cells) + " |")
    return lines


def claim_counts(summaries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How many claims hold: every check, per measure and curve, and the paper's own claims.

    The paper's own claims are the distinct ``paper`` ids of the experiments that are not a
    soaprl variant (context checks, ids ``soaprl:...``, are counted with the variants); one holds
    when every check sharing its id holds (on the marked measures).
    """
    kinds = ("executed", "evaluated")
    checks = [c for s in summaries for c in s["claims"]]
    out: dict[str, Any] = {
        "checks": {"all": len(checks), "executed": sum(c["reproduced"] for c in checks),
                   "evaluated": sum(c["reproduced_evaluated"] for c in checks)},
        "per_measure": {m: {k: sum(c["measures"][m][k]["reproduced"] for c in checks) for k in kinds}
                        for m in MEASURES},
    }
    paper: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        if not s.get("variant_of"):
            for c in s["claims"]:
                if not is_context(c):
                    paper.setdefault(f"{s['figure']}:{c['paper']}", []).append(c)
    # soaprl's variant figures and its context checks (``paper`` id ``soaprl:...``), apart.
    variants = [c for s in summaries for c in s["claims"] if s.get("variant_of") or is_context(c)]
    out["paper"] = {"distinct": len(paper),
                    "checks": sum(len(v) for v in paper.values()),
                    "executed": sum(all(c["reproduced"] for c in v) for v in paper.values()),
                    "evaluated": sum(all(c["reproduced_evaluated"] for c in v) for v in paper.values()),
                    "per_measure": {m: {k: sum(all(c["measures"][m][k]["reproduced"] for c in v)
                                               for v in paper.values()) for k in kinds}
                                    for m in MEASURES}}
    out["variants"] = {"checks": len(variants),
                       "executed": sum(c["reproduced"] for c in variants),
                       "evaluated": sum(c["reproduced_evaluated"] for c in variants)}
    return out


def headline(counts: dict[str, Any]) -> str:
    """The report's first line of numbers: the paper's claims, soaprl's variants, every measure."""
    p, v, ch = counts["paper"], counts["variants"], counts["checks"]
    text = (f"**The paper's {p['distinct']} distinct claims ({p['checks']} checks): {p['executed']} "
            f"reproduced on the executed rollouts, {p['evaluated']} on the evaluated mean policy, each "
            f"judged on the measure its words point to.**")
    if v["checks"]:
        text += (f" soaprl's added variants and context checks: {v['executed']} / {v['evaluated']} of "
                 f"{v['checks']} checks.")
    text += (f" All {ch['all']} checks: {ch['executed']} executed, {ch['evaluated']} evaluated. "
             "Under one measure for every claim (executed / evaluated, the paper's claims): "
             + "; ".join(f"{MEASURES[m].label} {c['executed']} / {c['evaluated']}"
                         for m, c in p["per_measure"].items()) + ".")
    return text


def _teaching_table(result: ExperimentResult) -> list[str]:
    lines = ["## Teaching stage", "",
             "REIRL / REIRLp: is the primal feasible (experts within epsilon of the samples' hull; "
             "docs/objectives.md), and the effective sample size of the sample weights at the end of "
             "the ascent (1 = collapsed onto one sample) after how many iterations; the cosine between "
             "REIRL's and REIRLp's weights (1: the preference prior changed nothing).", "",
             "| teacher seed | episodes run 1 | episodes run 2 | balanced 5000 | REIRL | REIRLp | cosine |",
             "|---|---|---|---|---|---|---|"]
    # With the absorbing-end variants learned too, their diagnostics and cosine as well.
    pairs = [("reirl", "reirlp")]
    for a, b, head in (("reirl-abs", "reirlp-abs", " REIRL-abs | REIRLp-abs | cosine (abs) |"),
                       ("reirl-boularias", "reirlp-boularias",
                        " REIRL (Boularias) | REIRLp (Boularias) | cosine (Boularias) |")):
        # Reward files on disk, or (a study recomputed from its data) their diagnostics.
        if any(a in (t.get("rewards") or t.get("reward_diagnostics") or {})
               for t in result.teaching.values()):
            pairs.append((a, b))
            lines[-2] += head
            lines[-1] += "---|---|---|"
    cosines = []
    for seed, t in sorted(result.teaching.items()):
        eps = t["episodes"]
        solved = "yes" if all(t["solved"]) else "no"
        diag = t.get("reward_diagnostics") or {}
        cells = []
        for a, b in pairs:
            cos = reward_cosine(t, a, b)
            if a == "reirl":
                cosines.append(cos)
            cells += [_diagnostics_cell(diag.get(a)), _diagnostics_cell(diag.get(b)),
                      "-" if cos is None else f"{cos:.5f}"]
        lines.append(f"| {seed} | {' | '.join(str(e) for e in eps)} | {solved} | {' | '.join(cells)} |")
    if cosines and all(c is not None and c >= 0.99 for c in cosines):
        diags = [(t.get("reward_diagnostics") or {}).get("reirl") or {} for t in result.teaching.values()]
        collapsed = all(d.get("primal_feasible") is False and d.get("effective_samples", 99) < 1.5
                        for d in diags)
        lines += ["", "**REIRL = REIRLp on every seed** (cosine >= 0.99)." + (
            " From the data above: the primal is infeasible, so the ascent has no maximum and the "
            "sample weights collapse onto the sample closest to the experts (ESS -> 1); REIRLp's "
            "reference distribution Q then multiplies one weight and drops out of the gradient. On "
            "the cart-pole the experts are the only episodes at the step cap: no eps up to the "
            "bound, nor an absorbing end, brings them into the samples' hull (docs/claims.md, "
            "scripts/reirl_eps_sweep.py)." if collapsed else " See docs/claims.md.")]
    return [*lines, ""]


def _reirl_cosine(teaching: dict[str, Any], names: tuple[str, str] = ("reirl", "reirlp")) -> float | None:
    """Cosine between the REIRL and REIRLp rewards (``names``) of a teaching stage (None: not on
    disk / zero)."""
    from soaprl.objectives.reward import LinearReward

    files = teaching.get("rewards") or {}
    if "dir" not in teaching or any(n not in files for n in names):
        return None
    try:
        # The absorbing weight is part of the reward (the Boularias construction learns one).
        a, b = (np.append(r.effective_w, [] if r.w_abs is None else [r.scale * r.w_abs])
                for r in (LinearReward.load(Path(teaching["dir"]) / files[n]) for n in names))
        if a.size != b.size:
            a, b = a[:min(a.size, b.size)], b[:min(a.size, b.size)]
    except (OSError, SoaprlError):
        return None
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else None


def _diagnostics_cell(d: Any) -> str:
    if not isinstance(d, dict):
        return "-"
    feasible = {True: "feasible", False: "infeasible"}.get(d.get("primal_feasible"), "?")
    # Converged at theta = 0 before any step: the eps box holds the samples' mean, w = 0.
    zero = ", **w = 0**" if d.get("iterations") == 0 and d.get("stop_reason") == "converged" else ""
    # An ascent stopped by its iteration cap has not converged: the cell says so.
    capped = " (**cap: not converged**)" if d.get("stop_reason") == "max_iter" else ""
    return (f"{feasible}, ESS {d.get('effective_samples', float('nan')):.2f} of {d.get('n_samples')}, "
            f"{d.get('iterations')} it.{capped}{zero}")


def _p(x: float | None) -> str:
    return "-" if x is None else f"{x:.3g}"


def _test_cell(t: dict[str, Any]) -> str:
    if not t["testable"]:
        return "not testable"
    p = f"p = {_p(t['p'])}" + (f", Holm {_p(t['p_holm'])}" if t.get("p_holm") is not None else "")
    return f"{t['verdict']} ({p})"


def teacher_headline(paper: Sequence[dict[str, Any]], family: dict[str, Any], teachers: int) -> str:
    """The teacher-level count of the paper's claims (the study's verdicts when it has many teachers)."""
    def n(kind: str, v: str) -> int:
        return sum(r[kind] == v for r in paper)
    return (f"**Teacher as the unit ({teachers} teachers; paired t-tests on per-teacher means, TOST "
            f"for \"similar\" and \"around\", Holm over {family['family']} tests at "
            f"{family['alpha']}): of the paper's {len(paper)} distinct claims, executed "
            f"{n('executed', 'holds')} hold / {n('executed', 'fails')} fail / "
            f"{n('executed', 'not testable')} not testable; evaluated {n('evaluated', 'holds')} / "
            f"{n('evaluated', 'fails')} / {n('evaluated', 'not testable')}.**")


def teacher_level_section(summaries: Sequence[dict[str, Any]], family: dict[str, Any],
                          paper: Sequence[dict[str, Any]]) -> list[str]:
    """The teacher-level verdicts: every check (pointed measure, AUC, episodes to the cap) and
    the paper's claims."""
    if not summaries or not summaries[0].get("teacher_claims"):
        return []
    teachers = summaries[0]["teacher_claims"][0]["teachers"] if summaries[0]["teacher_claims"] else 0
    lines = ["## Teacher-level verdicts", "",
             f"The unit of replication is the teacher ({teachers} here): each curve's runs are averaged "
             "per teacher, and a check is a one-sided paired t-test over the teachers' values of its "
             "contrasts (\"a outperforms b by m\": a - (1 + m) b > 0; \"around x% of\" [lo, hi]: "
             "a - lo b > 0 and hi b - a > 0; \"similar\" within tol: two one-sided tests, TOST); a "
             "check of several contrasts takes the largest p. The family of the paper's claims' "
             f"pointed tests (executed and evaluated: {family['family']} tests) is corrected by "
             f"{family['method']} at {family['alpha']}; the AUC and episodes-to-the-cap columns are "
             "reported beside, uncorrected. Not testable: the check compares one reward with itself "
             "(REIRL = REIRLp on the paper's construction) or every teacher's value is the same. "
             "CI: 95% t-interval of the per-teacher mean difference a - b.", "",
             "| fig. | check | measure | executed | evaluated | a - b (executed, 95% CI) | AUC (ex / ev) "
             "| to the cap (ex / ev) |", "|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        for c in s.get("teacher_claims", []):
            t = c["tests"][c["measure"]]
            ex = t["executed"]
            ci = (f"{ex['diff']:.0f} [{ex['diff_ci95'][0]:.0f}, {ex['diff_ci95'][1]:.0f}]"
                  if ex["testable"] else "-")
            side = [f"{c['tests'][m]['executed']['verdict']} / {c['tests'][m]['evaluated']['verdict']}"
                    for m in ("auc", "to_cap")]
            tag = " (context)" if is_context(c) else ""
            lines.append(f"| {s['figure']} | {c['text']}{tag} | {MEASURES[c['measure']].label} | "
                         f"{_test_cell(t['executed'])} | {_test_cell(t['evaluated'])} | {ci} | "
                         f"{side[0]} | {side[1]} |")
    reasons = {t["reason"] for s in summaries for c in s.get("teacher_claims", [])
               for t in c["tests"][c["measure"]].values() if not t["testable"]}
    if reasons:
        lines += ["", "Not testable, why: " + "; ".join(sorted(reasons)) + "."]
    lines += ["", "The paper's claims (each holds when all its checks hold; judged on the Boularias "
              "construction where the paper's cannot test it):", "",
              "| claim | judged on | executed | evaluated |", "|---|---|---|---|"]
    for r in paper:
        lines.append(f"| {r['id']} | {r['construction']} | {r['executed']} | {r['evaluated']} |")
    return [*lines, ""]
