"""REIRL / REIRLp on a study's taught sessions: the eps sweep, the fixed budget, the absorbing end.

    python scripts/reirl_eps_sweep.py TEACHING_DIR [TEACHING_DIR ...] [--absorbing] [--json OUT]

Each TEACHING_DIR is one teacher seed's teaching folder of a reproduction (``OUT/teaching/
<task>-<teacher>-seed<s>-<key>``, holding run1.db, run2.db). For every eps scale of
:data:`soaprl.objectives.reirl.EPS_SCALES` (x the derived Hoeffding bound, one value for every
seed) and for the fixed-budget solver, prints per seed: the derived mean eps, nonzero weights
of REIRL and REIRLp, |theta|, the effective sample size at the end, the cosine between REIRL's
and REIRLp's weights, and the leave-one-session-out held-out log-likelihood of the left-out
expert (teaching data only); then the scale that criterion picks for REIRL and for REIRLp.

``--absorbing`` turns on the objectives' absorbing end of episode
(:mod:`soaprl.objectives.absorbing`, Kostrikov et al. 2019): each episode's counts gain the
padded steps up to the horizon as one more feature, so the short samples and the long expert
carry the same total mass. The best eps on transfer needs RL runs: the study configs take
``[teaching.learners] reirl = { eps_scale = ... }`` (one value for all seeds).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.objectives.absorbing import resolve_horizon
from soaprl.objectives.reirl import (
    EPS_SCALES,
    ReirlConfig,
    ReirlLearner,
    ReirlpLearner,
    build_problem,
    effective_sample_size,
    heldout_log_likelihood,
    primal_feasibility,
    solve_dual,
)
from soaprl.store.sessions import read_session
from soaprl.task import get_task
from soaprl.trajectory import Session


def _cos(a: np.ndarray, b: np.ndarray) -> float | None:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else None


def one_seed(sessions: list[Session], spec: Any, config: ReirlConfig) -> dict[str, Any]:
    """REIRL and REIRLp of one teacher seed under ``config``: weights' stats, ESS, cosine."""
    out: dict[str, Any] = {}
    thetas = {}
    absorbing = resolve_horizon(sessions, spec, config.absorbing) is not None
    for name, prefs in (("reirl", False), ("reirlp", True)):
        problem, _ = build_problem(sessions, spec, config, prefs)
        theta, report = solve_dual(problem, config)
        thetas[name] = theta
        _, _, p = problem.smooth(theta)
        hull = primal_feasibility(problem)
        out[name] = {"nonzero": int(np.count_nonzero(theta)), "theta_norm": float(np.linalg.norm(theta)),
                     "ess": effective_sample_size(p), "n_samples": int(problem.samples.shape[0]),
                     "iterations": report["iterations"], "stop": report["reason"],
                     "feasible": hull["primal_feasible"], "hull_gap": hull["hull_gap"],
                     "eps_mean": float(problem.eps.mean())}
        if absorbing:
            # The padded count of the closest sample against the expert's (0 when it ran to H)
            # and eps: the hull reaches the expert in that feature only if it is within eps.
            out[name]["absorbing"] = {"expert": float(problem.f_hat[-1]),
                                      "closest_sample": float(problem.samples[:, -1].min()),
                                      "eps": float(problem.eps[-1])}
    out["cosine"] = _cos(thetas["reirl"], thetas["reirlp"])
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the sweep (and write it as JSON with --json)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--absorbing", action="store_true",
                    help="the absorbing end of episode on, whatever the sessions recorded")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-heldout", action="store_true", help="skip the leave-one-session-out scores")
    args = ap.parse_args(argv)
    try:
        seeds = []
        for d in args.dirs:
            runs = sorted(d.glob("run*.db"))
            if not runs:
                raise SoaprlError(f"{d}: no run*.db sessions (a teaching folder of a reproduction)")
            seeds.append([read_session(r) for r in runs])
    except SoaprlError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    spec = get_task(seeds[0][0].task).reward_features()
    base = ReirlConfig(absorbing=True) if args.absorbing else ReirlConfig()
    variants = [(f"eps x {k:g}", replace(base, eps_scale=k)) for k in EPS_SCALES]
    variants.append(("fixed budget (100 x 0.01), eps x 1", replace(base, solver="fixed")))
    rows: dict[str, Any] = {}
    print("| variant | seed | eps mean | REIRL nonzero, abs theta, ESS | REIRLp nonzero, abs theta, ESS | "
          "cosine | feasible | held-out ln P(expert) REIRL / REIRLp |")
    print("|---|---|---|---|---|---|---|---|")
    for label, cfg in variants:
        per = []
        for i, sessions in enumerate(seeds):
            r = one_seed(sessions, spec, cfg)
            if not args.no_heldout and not args.absorbing and len(sessions) >= 2:
                r["heldout"] = {"reirl": heldout_log_likelihood(sessions, spec, ReirlLearner(cfg)),
                                "reirlp": heldout_log_likelihood(sessions, spec, ReirlpLearner(cfg))}
            per.append(r)
            a, b = r["reirl"], r["reirlp"]
            cos = "-" if r["cosine"] is None else f"{r['cosine']:.5f}"
            held = r.get("heldout")
            held_s = "-" if not held else f"{held['reirl']:.3f} / {held['reirlp']:.3f}"
            print(f"| {label} | {args.dirs[i].name.split('-seed')[-1][:1]} | {a['eps_mean']:.3g} | "
                  f"{a['nonzero']}, {a['theta_norm']:.3g}, {a['ess']:.2f}/{a['n_samples']} | "
                  f"{b['nonzero']}, {b['theta_norm']:.3g}, {b['ess']:.2f}/{b['n_samples']} | {cos} | "
                  f"{a['feasible']}/{b['feasible']} ({a['hull_gap']:.3g}) | {held_s} |")
            if "absorbing" in a and i == 0 and label.endswith(" 1"):
                print(f"<!-- absorbing feature, seed 0: {a['absorbing']} -->")
        rows[label] = per
    chosen = {}
    if not args.no_heldout and not args.absorbing:
        for name in ("reirl", "reirlp"):
            totals = {k: sum(r["heldout"][name] for r in rows[f"eps x {k:g}"]) for k in EPS_SCALES}
            best = max(EPS_SCALES, key=lambda k: (round(totals[k], 12), k))
            chosen[name] = {"scale": best, "totals": totals}
            listing = ", ".join(f"{k:g}: {v:.3f}" for k, v in totals.items())
            print(f"\n{name}: leave-one-session-out picks eps x {best:g} (summed held-out ln P: {listing})")
    if args.json:
        body = {"absorbing": args.absorbing, "rows": rows, "chosen": chosen}
        args.json.write_text(json.dumps(body, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
