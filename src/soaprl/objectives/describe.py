"""A JSON-ready summary of a reward file, for ``soaprl inspect REWARD.json``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.jsonio import read_artifact
from soaprl.objectives.early_end import early_end_warning
from soaprl.objectives.metrics import baseline_for, epic_to_baseline
from soaprl.objectives.reward import REWARD_FORMAT, REWARD_KIND, LinearReward

#: Fixed so that inspecting the same file twice prints the same EPIC distance.
DESCRIBE_SEED = 0
DESCRIBE_STATES = 20000


def describe_reward(path: str | Path) -> dict[str, Any]:
    """Method, provenance, weight statistics, and EPIC distance to the task's baseline.

    The EPIC distance is over the task's documented state distribution (see
    `soaprl.objectives.metrics`), drawn with a fixed seed; it is None, with the reason
    in ``epic_note``, when the task has no baseline or the reward is constant there.
    """
    path = Path(path)
    header = read_artifact(path, REWARD_KIND, REWARD_FORMAT)
    reward = LinearReward.load(path)
    w = reward.effective_w
    spec = reward.spec
    out: dict[str, Any] = {
        "path": str(path),
        "kind": REWARD_KIND,
        "soaprl_version": header.get("soaprl_version"),
        "task": reward.task,
        "method": reward.method,
        "features": {
            "n_features": spec.n_features,
            "dims": list(spec.dims),
            "names": list(spec.names),
            "counts": list(spec.counts),
            "normalized": spec.normalized,
            "additive": spec.additive,
        },
        "scale": reward.scale,
        "sessions": list(reward.sessions),
        "weights": {
            "min": float(w.min()),
            "max": float(w.max()),
            "mean": float(w.mean()),
            "std": float(w.std()),
            "l2": float(np.linalg.norm(w)),
            "nonzero": int(np.count_nonzero(w)),
        },
        "spec_matches_task": _spec_matches_task(reward),
        "absorbing": None if not reward.absorbing else {
            "w": reward.scale * float(reward.w_abs), "horizon": reward.horizon},
        "warning": early_end_warning(reward),
        "ensemble": None if reward.ensemble is None else {
            "members": int(reward.ensemble.shape[0]),
            "seed": reward.config.get("ensemble", {}).get("seed")},
    }
    stop = reward.config.get("stop")
    if isinstance(stop, dict):
        out["stop"] = {k: stop[k] for k in ("reason", "iterations", "subgradient_norm") if k in stop}
    diagnostics = reward.config.get("diagnostics")
    if isinstance(diagnostics, dict):
        out["diagnostics"] = diagnostics
    try:
        base = baseline_for(reward.task)
        out["epic_to_baseline"] = epic_to_baseline(
            reward, np.random.default_rng(DESCRIBE_SEED), DESCRIBE_STATES
        )
        out["epic_note"] = base.description
    except SoaprlError as exc:
        out["epic_to_baseline"] = None
        out["epic_note"] = str(exc)
    return out


def _spec_matches_task(reward: LinearReward) -> bool | None:
    from soaprl.task import get_task

    try:
        return reward.spec.same_as(get_task(reward.task).reward_features())
    except SoaprlError:
        return None  # a task this soaprl does not know


def diagnostics_line(diagnostics: dict[str, Any]) -> str:
    """One line for people: REIRL's feasibility, effective sample size, iterations, eps."""
    ess = diagnostics.get("ess_per_iteration") or []
    feasible = diagnostics.get("primal_feasible")
    verdict = ("feasible (experts within eps of the samples' hull)" if feasible
               else "infeasible (experts farther than eps from the samples' hull by "
               f"{diagnostics.get('hull_gap', float('nan')):.3g}; the dual has no maximum)"
               if feasible is False else "feasibility unknown")
    eps = diagnostics.get("eps", {})
    first = f"{ess[0][1]:.1f} -> " if ess else ""
    return (f"primal {verdict}; effective sample size {first}{diagnostics.get('effective_samples', 0):.2f} "
            f"of {diagnostics.get('n_samples')} samples; {diagnostics.get('iterations')} iterations "
            f"({diagnostics.get('stop_reason')}), final subgradient norm "
            f"{diagnostics.get('subgradient_norm', float('nan')):.3g}; "
            f"eps mean {eps.get('mean', float('nan')):.3g} "
            f"(delta {eps.get('delta')}, scale {eps.get('scale')}, H {eps.get('horizon')}, "
            f"n {eps.get('n_experts')})")
