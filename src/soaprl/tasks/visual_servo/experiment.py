"""`soaprl reproduce visual-servo`: the paper's section IV-B (Figs. 6 and 7) in simulation.

Teaching: per teacher seed, two SOAP runs on the A1 + A4 arm with w chained (the second run
starts from the first run's reward, the policy afresh), then REIRL and REIRLp learned from
both sessions. Transfer: A1 + A4 locked, A3 + A6 active, RL from scratch with each learned
reward and with the baseline (eq. 8); every episode is measured with eq. 8. Then Fig. 6 (the
SOAP reward's landscape over the image plane), Fig. 7a (mean +- std learning curves of the
baseline return), Fig. 7b (one SOAP-driven run measured by both rewards) and `report.md`, the
paper's claims each marked reproduced or not from the numbers.

Jobs are top-level functions on JSON payloads that draw every random number from seeds in the
payload, so the numbers do not depend on the executor, the worker count or the order. Each
finished job is committed to ``results.db`` (hash-keyed): a rerun skips what is done.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.rl.loop import evaluation_points

#: The paper's curves, in legend and table order; learned rewards first.
REWARDS = ("soap", "reirl", "reirlp", "baseline")
#: soaprl's variants beside them (`soaprl.experiments.config.VARIANT_REWARDS`); the
#: claims are the paper's, made on the paper's curves alone.
VARIANTS = ("bt", "soap-abs", "reirl-abs", "reirlp-abs", "bt-abs")
LABELS = {"soap": "SOAP", "reirl": "REIRL", "reirlp": "REIRLp", "baseline": "Baseline (eq. 8)",
          "bt": "BT", "soap-abs": "SOAP-abs", "reirl-abs": "REIRL-abs", "reirlp-abs": "REIRLp-abs",
          "bt-abs": "BT-abs"}
FIGURES = ("6", "7")
#: Within this factor of the reference controller's tracking error counts as taught (issue 6).
TAUGHT_FACTOR = 2.0
#: Fig. 7b: the learned return must correlate with the baseline return at least this much.
TRACKING_CORRELATION = 0.7


@dataclass(frozen=True)
class VisualServoExperiment:
    """Settings of the visual-servoing reproduction (full and quick variants below)."""

    teacher: str = "noisy"
    """Simulated teacher preset."""
    teacher_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Teacher seeds; seed s teaches its two runs with TeachConfig seeds 2s and 2s + 1."""
    max_episodes: tuple[int, int] = (60, 60)
    """Episode budget of each teaching run (the green light usually comes far earlier)."""
    runs: int = 20
    """RL runs per reward, spread evenly over the teacher seeds (run j: seed j mod n)."""
    episodes: int = 100
    """Episodes per RL run."""
    method: str = "power"
    """Policy search method (``power`` or ``cem``)."""
    policy: str = "p"
    """What the transfer RL explores (``soaprl.tasks.visual_servo.rollout.VS_POLICIES``): ``p``, four gains
    of a saturating proportional controller on tanh of the image position; ``pd`` adds the image
    velocities (8 gains); ``grid``, every weight of the teaching policy's 441 features (882)."""
    search_options: dict[str, Any] = field(default_factory=dict)
    """Overrides of the task-tuned search options
    (``soaprl.tasks.visual_servo.rollout.VS_SEARCH_OPTIONS[policy][method]``)."""
    roll_out_start: bool | None = None
    """The first RL episode rolls out the start policy unperturbed (None: the policy's default,
    ``soaprl.tasks.visual_servo.rollout.VS_ROLL_OUT_START``, on for ``p``)."""
    learners: dict[str, Any] = field(default_factory=dict)
    """Options of the IRL learners, the same for every teacher seed (e.g. ``{"reirl": {"eps_scale":
    1.0}}``); empty: the learners' defaults (REIRL's epsilon from Boularias et al.'s bound)."""
    rl_seed: int = 0
    """Root seed of the RL runs; run j of every reward uses [rl_seed, j] (common random numbers)."""
    window: int = 10
    """Episodes averaged at the start and at the end of a run."""
    improve_margin: float = 0.1
    """'Clearly better': the last window's mean return beats the first's by this fraction of
    its magnitude (the tracking error is at least this much lower)."""
    rewards: tuple[str, ...] = REWARDS
    """The curves of Fig. 7a: the paper's four, then any of soaprl's `VARIANTS`."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


#: REIRL's and REIRLp's eps, x the derived Hoeffding bound, one value for every seed: the scale
#: leave-one-session-out picks from the full study's taught sessions (docs/claims.md: at the
#: bound itself both learn w = 0 on every seed).
SELECTED_LEARNERS: dict[str, Any] = {"reirl": {"eps_scale": 0.03}, "reirlp": {"eps_scale": 0.03}}
#: The full and quick settings (the built-in configs configs/visual-servo-paper[-quick].toml hold
#: the same; tests check they agree).
FULL = VisualServoExperiment(learners=SELECTED_LEARNERS, rewards=(*REWARDS, *VARIANTS))
QUICK = VisualServoExperiment(teacher_seeds=(0, 1), max_episodes=(30, 30), runs=4, episodes=30, window=5,
                              learners=SELECTED_LEARNERS, rewards=(*REWARDS, "bt"))


# --- jobs: the generic teaching and training jobs, and their results as the analysis reads them ---


def teaching_runs(exp: VisualServoExperiment, seed: int) -> list[dict[str, Any]]:
    """The chained teaching runs of teacher seed ``seed`` (TeachConfig seeds 2s and 2s + 1).

    Both runs see the same deterministic env and start from a zero policy, so they need
    different teacher seeds (``run_seeds = "distinct"``) or the second would replay the first.
    """
    return config_of(exp, ("6",)).teaching.runs(seed)


def teaching_view(result: dict[str, Any], tdir: Path) -> dict[str, Any]:
    """A generic teaching job's result in the analysis's terms (tracking errors, reward weights)."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.tasks.visual_servo.task import teaching_reference_error

    per_step = 100.0 * 600  # eq. 8 scale x steps: return -> mean tracking error
    weights, eps = {}, {}
    for name, file in result["rewards"].items():
        reward = LinearReward.load(tdir / file)
        weights[name] = reward.effective_w.tolist()
        learner = reward.config.get("learner")
        eps[name] = learner.get("eps_scale") if isinstance(learner, dict) else None
    return {
        **result,
        "errors": [[float(x["mean_tracking_error"]) for x in run] for run in result["extras"]],
        "policy_errors": [-float(r) / per_step for r in result["policy_returns"]],
        "reference_error": teaching_reference_error(),
        "reward_weights": weights,
        "learner_eps_scale": eps,
        "reirl_diagnostics": {name: _diagnostics_row(d) for name, d in
                              result.get("reward_diagnostics", {}).items() if isinstance(d, dict)},
    }


def _diagnostics_row(d: dict[str, Any]) -> dict[str, Any]:
    # The report's summary of REIRL's diagnostics (the per-iteration trace stays in the file).
    ess = d.get("ess_per_iteration") or [[0, float("nan")]]
    return {"feasible": d.get("primal_feasible"), "hull_gap": d.get("hull_gap"),
            "ess_first": float(ess[0][1]), "ess_last": float(d.get("effective_samples", ess[-1][1])),
            "n_samples": d.get("n_samples"), "iterations": d.get("iterations"),
            "stop_reason": d.get("stop_reason"), "subgradient_norm": d.get("subgradient_norm"),
            "eps_mean": (d.get("eps") or {}).get("mean")}


def run_view(result: dict[str, Any]) -> dict[str, Any]:
    """A generic RL run's result in the analysis's terms (eq. 8 returns, tracking error)."""
    final = float(result["eval_env_returns"][-1])
    return {
        **result,
        "episodes": len(result["env_returns"]),
        "baseline_returns": result["env_returns"],
        "learned_returns": result["returns"],
        "eval_baseline_returns": result["eval_env_returns"],
        "final_baseline_return": final,
        "final_tracking_error": -final / (100.0 * 600),
    }


# --- analysis ---------------------------------------------------------------------------------


def improved_runs(returns: np.ndarray, window: int, margin: float) -> np.ndarray:
    """Per run: the last ``window`` episodes' mean return beats the first's by ``margin`` x |first|."""
    first = returns[:, :window].mean(axis=1)
    last = returns[:, -window:].mean(axis=1)
    return last > first + margin * np.abs(first)


def _proportional(a: Sequence[float], b: Sequence[float]) -> bool:
    """``b`` is a positive multiple of ``a`` (and neither is zero): the same reward up to scale."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if not np.any(a) or not np.any(b):
        return False
    k = float(a @ b) / float(a @ a)
    return k > 0 and bool(np.allclose(k * a, b, rtol=1e-9, atol=1e-12 * float(np.abs(b).max())))


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if a.size < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def center_rank(weights: Sequence[float]) -> dict[str, float]:
    """Where the reward at the image centre ranks among its values over the frame (61 x 61)."""
    from soaprl.tasks.visual_servo.task import visual_servo_reward_features

    spec = visual_servo_reward_features()
    axis = np.linspace(-1.0, 1.0, 61)
    gx, gy = np.meshgrid(axis, axis, indexing="ij")
    states = np.zeros((gx.size, spec.state_size))
    states[:, 0], states[:, 1] = gx.ravel(), gy.ravel()
    values = spec.batch(states) @ np.asarray(weights, dtype=np.float64)
    centre = float(spec(np.zeros(spec.state_size)) @ np.asarray(weights, dtype=np.float64))
    peak = int(values.argmax())
    return {"centre": centre, "max": float(values.max()), "min": float(values.min()),
            "percentile": mid_rank_percentile(values, centre),
            "peak_x": float(states[peak, 0]), "peak_y": float(states[peak, 1])}


def mid_rank_percentile(values: np.ndarray, x: float) -> float:
    """100 x (share of values below x + half the share equal to x): a constant reward gives 50.

    Values within 1e-9 of the values' range (or of |x| when the range is 0) count as equal,
    so round-off does not rank a flat reward.
    """
    v = np.asarray(values, dtype=np.float64)
    tol = 1e-9 * max(float(np.ptp(v)), abs(x), 1e-300)
    below, equal = np.mean(v < x - tol), np.mean(np.abs(v - x) <= tol)
    return float(100.0 * (below + 0.5 * equal))


#: Fig. 6's valleys: the reward at a via point is compared with its mean on a ring this far
#: around it (one RBF spacing of the 5 x 5 grid over [-1, 1]).
VALLEY_RADIUS = 0.5


def valleys(weights: Sequence[float], points: Sequence[tuple[float, float]]) -> list[dict[str, Any]]:
    """Per image point: the reward there, its mean on a ring around it, the centre's; valley or not.

    A valley (Fig. 6: "3 subtle valleys ... the three situations of the episode when the
    moving object stops"): the reward at the point is below its mean on the ring of radius
    `VALLEY_RADIUS` around it (the ring's points inside the frame) and below the centre's.
    """
    from soaprl.tasks.visual_servo.task import visual_servo_reward_features

    spec = visual_servo_reward_features()
    w = np.asarray(weights, dtype=np.float64)

    def at(xy: np.ndarray) -> np.ndarray:
        states = np.zeros((xy.shape[0], spec.state_size))
        states[:, :2] = xy
        return spec.batch(states) @ w

    centre = float(at(np.zeros((1, 2)))[0])
    angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    out = []
    for x, y in points:
        ring = np.stack([x + VALLEY_RADIUS * np.cos(angles), y + VALLEY_RADIUS * np.sin(angles)], axis=1)
        ring = ring[np.all(np.abs(ring) <= 1.0, axis=1)]
        here = float(at(np.array([[x, y]]))[0])
        around = float(at(ring).mean()) if ring.size else float("nan")
        out.append({"x": float(x), "y": float(y), "reward": here, "ring_mean": around, "centre": centre,
                    "valley": bool(here < around and here < centre)})
    return out


def reference_behaviours() -> dict[str, np.ndarray]:
    """Observations s_0 .. s_{T-1} on the locked arm of holding still and of tracking (the IBVS)."""
    from soaprl.tasks.visual_servo.rollout import VisualServoRollout
    from soaprl.tasks.visual_servo.task import TRANSFER_ENV_OPTIONS, make_visual_servo_env
    from soaprl.tasks.visual_servo.teacher import IBVSController, rollout_states

    env = make_visual_servo_env(**TRANSFER_ENV_OPTIONS)
    tracking = rollout_states(env, IBVSController(env.param_array, env.active_joints))
    rollout = VisualServoRollout()
    hold = rollout.run(np.zeros(rollout.n_params), record=True).states
    return {"holding still": hold[:, :4], "tracking": tracking}


def reward_signal(weights: Sequence[float], behaviours: dict[str, np.ndarray]) -> dict[str, Any]:
    """Does a learned reward rank tracking on the locked arm above holding still and above the edge?

    ``margin_over_holding``: the tracking episode's learned return minus holding still's;
    ``margin_over_edge``: minus keeping the target all episode at the frame edge's best point
    (where a lost target is reported). Both per step, as a fraction of the reward's range over
    the frame (scale-free; negative: the reward prefers the other behaviour).
    """
    from soaprl.tasks.visual_servo.task import visual_servo_reward_features

    spec = visual_servo_reward_features()
    w = np.asarray(weights, dtype=np.float64)
    rank = center_rank(w)
    axis = np.linspace(-1.0, 1.0, 61)
    ones = np.ones_like(axis)
    edge = np.zeros((4 * axis.size, spec.state_size))
    edge[:, 0] = np.concatenate([axis, axis, -ones, ones])
    edge[:, 1] = np.concatenate([-ones, ones, axis, axis])
    edge_best = float((spec.batch(edge) @ w).max())
    steps = len(behaviours["tracking"])
    track = float(spec.summed(behaviours["tracking"]) @ w) / steps
    hold = float(spec.summed(behaviours["holding still"]) @ w) / steps
    span = rank["max"] - rank["min"]
    return {"margin_over_holding": (track - hold) / span if span > 0 else 0.0,
            "margin_over_edge": (track - edge_best) / span if span > 0 else 0.0,
            "zero": not np.any(w)}


def via_point_image_positions() -> list[tuple[float, float]]:
    """Image (x, y) of each via point as the home camera sees it (where early episodes lag)."""
    from soaprl.tasks.visual_servo.env import S_Q, target_in_camera
    from soaprl.tasks.visual_servo.task import TEACH_ENV_OPTIONS, make_visual_servo_env

    env = make_visual_servo_env(**TEACH_ENV_OPTIONS)
    state = env.initial_state()
    out = []
    for u, v in env.params.via_points:
        p = np.empty(3)
        target_in_camera(np.ascontiguousarray(state[S_Q : S_Q + 7]), u, v, env.param_array, p)
        out.append((float(p[0] / (p[2] * env.param_array[31])), float(p[1] / (p[2] * env.param_array[32]))))
    return out


def _by_teacher_seed(exp: VisualServoExperiment, values: np.ndarray, mean: bool = False) -> dict[str, Any]:
    # Run j used teacher seed j mod n (the baseline's runs share the RL seeds, not a teacher).
    out: dict[str, Any] = {}
    for k, s in enumerate(exp.teacher_seeds):
        v = values[k :: len(exp.teacher_seeds)]
        out[str(s)] = float(v.mean()) if mean else f"{int(np.sum(v))}/{v.size}"
    return out


def holding_still_return() -> float:
    """Baseline return of the zero policy (the arm holds still) on the transfer env."""
    from soaprl.tasks.visual_servo.rollout import VisualServoRollout

    rollout = VisualServoRollout()
    return rollout.run(np.zeros(rollout.n_params)).baseline_return


def analyse(exp: VisualServoExperiment, teaching: dict[int, dict[str, Any]],
            runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Every number the figures, the report and the claims use (JSON-ready).

    Both learning curves of every run: the executed exploration episodes and the mean policy
    evaluated without exploration every k episodes (``eval_baseline_returns`` at
    ``eval_episodes``). Tables and the Fig. 7a claims are made on each; Fig. 7b is about
    executed episodes by the paper's own description, and Fig. 6 about the reward alone.
    """
    from soaprl.experiments.claims import evaluate_claim_on_curves, measure_per_run

    steps = runs[next(iter(runs))][0]["episodes"] if runs else exp.episodes
    per_step = 100.0 * 600  # eq. 8 scale x steps: return -> mean tracking error
    hold = holding_still_return()
    curves: dict[str, Any] = {}
    per_run: dict[str, np.ndarray] = {}
    per_run_eval: dict[str, np.ndarray] = {}
    for name, rows in runs.items():
        base = np.array([r["baseline_returns"] for r in rows], dtype=float)
        last = base[:, -exp.window:].mean(axis=1)
        per_run[name] = last
        first = base[:, : exp.window].mean(axis=1)
        improved = improved_runs(base, exp.window, exp.improve_margin)
        evals = np.array([r["eval_baseline_returns"] for r in rows], dtype=float)
        x = np.asarray(rows[0]["eval_episodes"], dtype=float)
        # The mean policy during the final window (evaluations after >= episodes - window).
        eval_last = evals[:, x >= steps - exp.window].mean(axis=1)
        per_run_eval[name] = eval_last
        curves[name] = {
            "label": LABELS[name],
            "runs": int(base.shape[0]),
            "first_mean": float(first.mean()),
            "final_mean": float(last.mean()),
            "final_std": float(last.std()),
            "final_error": float(-last.mean() / per_step),
            "first_error": float(-first.mean() / per_step),
            "mean_policy_error": float(np.mean([r["final_tracking_error"] for r in rows])),
            "improved_runs": int(improved.sum()),
            # Exploration makes the first episodes worse than holding still, so a run can
            # "improve" by merely exploring less; beating the zero policy is the stricter bar.
            "beats_holding_still": int(np.sum(last > hold)),
            "improved_by_teacher_seed": _by_teacher_seed(exp, improved),
            "final_error_by_teacher_seed": _by_teacher_seed(exp, -last / per_step, mean=True),
            "curve_mean": base.mean(axis=0).tolist(),
            "curve_std": base.std(axis=0).tolist(),
            "eval_episodes": x.tolist(),
            "eval_final_mean": float(eval_last.mean()),
            "eval_final_std": float(eval_last.std()),
            "eval_final_error": float(-eval_last.mean() / per_step),
            "eval_beats_holding_still": int(np.sum(eval_last > hold)),
            "eval_curve_mean": evals.mean(axis=0).tolist(),
            "eval_curve_std": evals.std(axis=0).tolist(),
        }
    finals = {k: v["final_mean"] for k, v in curves.items()}
    base_final = finals.get("baseline")
    base_eval = curves["baseline"]["eval_final_mean"] if "baseline" in curves else None
    for c in curves.values():
        # Returns are negative, so the ratio to the baseline's is also the ratio of tracking
        # errors: below 100% is better than the baseline.
        c["pct_of_baseline"] = 100.0 * c["final_mean"] / base_final if base_final else None
        c["eval_pct_of_baseline"] = 100.0 * c["eval_final_mean"] / base_eval if base_eval else None

    seeds = sorted(teaching)
    ref = {s: teaching[s]["reference_error"] for s in seeds}
    teach_rows = [{
        "seed": s,
        "zero_rewards": [n for n, w in teaching[s]["reward_weights"].items() if not np.any(w)],
        "episodes": teaching[s]["episodes"],
        "solved": teaching[s]["solved"],
        "last_episode_ratio": [e[-1] / ref[s] for e in teaching[s]["errors"]],
        "policy_ratio": [e / ref[s] for e in teaching[s]["policy_errors"]],
        "reference_error": ref[s],
    } for s in seeds]
    # String keys: the summary goes through JSON, which would turn int keys into strings.
    centre = {str(s): center_rank(teaching[s]["reward_weights"]["soap"]) for s in seeds}
    behaviours = reference_behaviours()
    reward_checks = {
        str(s): {name: {**center_rank(w), **reward_signal(w, behaviours),
                        "eps_scale": teaching[s].get("learner_eps_scale", {}).get(name),
                        "diagnostics": teaching[s].get("reirl_diagnostics", {}).get(name)}
                 for name, w in teaching[s]["reward_weights"].items()}
        for s in seeds
    }
    same = [s for s in seeds if _proportional(teaching[s]["reward_weights"]["reirl"],
                                              teaching[s]["reward_weights"]["reirlp"])]

    claims: list[dict[str, Any]] = []
    # Fig. 6: "high reward to situations where the object is in the center of the camera frame".
    top = [s for s in seeds if centre[str(s)]["percentile"] >= 90.0]
    fig6_seed = seeds[0]
    pcts = ", ".join(f"seed {s}: {centre[str(s)]['percentile']:.0f}th pct" for s in seeds)
    claims.append({
        "figure": "6",
        "text": "the SOAP reward is high where the object is at the image centre",
        "reproduced": centre[str(fig6_seed)]["percentile"] >= 90.0 and 2 * len(top) > len(seeds),
        "reproduced_evaluated": None,  # about the reward itself, no learning curve
        "detail": f"the centre is in the top 10% of the frame's rewards for {len(top)} of {len(seeds)} "
                  f"teacher seeds ({pcts}); Fig. 6 shows seed {fig6_seed}",
    })
    # Fig. 6: "3 subtle valleys ... correspond to the three situations of the episode when the
    # moving object stops", i.e. at the via points as the camera saw them while teaching.
    vias = via_point_image_positions()
    valley = {str(s): valleys(teaching[s]["reward_weights"]["soap"], vias) for s in seeds}
    all_three = [s for s in seeds if all(v["valley"] for v in valley[str(s)])]
    counts = ", ".join(f"seed {s}: {sum(v['valley'] for v in valley[str(s)])}/{len(vias)}" for s in seeds)
    claims.append({
        "figure": "6",
        "text": "the SOAP reward has a valley at each of the via points where the object stops",
        "reproduced": bool(fig6_seed in all_three and 2 * len(all_three) > len(seeds)),
        "reproduced_evaluated": None,
        "detail": f"below its mean on a ring of radius {VALLEY_RADIUS} and below the centre at every via "
                  f"point for {len(all_three)} of {len(seeds)} teacher seeds (valleys per seed: {counts}); "
                  f"Fig. 6 shows seed {fig6_seed}",
    })
    fig7: dict[str, Any] = {}
    if runs:
        others = [n for n in curves if n in REWARDS and n != "soap"]  # the paper's curves
        verdicts = evaluate_claim_on_curves("greater_all", {"a": ["soap"], "b": others},
                                            {"executed": per_run, "evaluated": per_run_eval})
        # The same claim on the area under the curve (the conclusion's "better convergence"),
        # shown beside the final window the words "obtains the highest return" point to.
        auc = {"executed": {}, "evaluated": {}}
        for name, rows in runs.items():
            base = np.array([r["baseline_returns"] for r in rows], dtype=float)
            evals = np.array([r["eval_baseline_returns"] for r in rows], dtype=float)
            xe = np.asarray(rows[0]["eval_episodes"], dtype=float)
            kw = {"episodes": steps, "window": exp.window, "cap": np.inf}
            auc["executed"][name] = measure_per_run(base, np.arange(1, steps + 1, dtype=float), "auc", **kw)
            auc["evaluated"][name] = measure_per_run(evals, xe, "auc", **kw)
        on_auc = evaluate_claim_on_curves("greater_all", {"a": ["soap"], "b": others}, auc)
        mark = {True: "holds", False: "fails"}
        claims.append({"figure": "7a", **_on_both(verdicts), "measure": "final",
                       "text": "SOAP obtains the highest average return (eq. 8), higher than the baseline's",
                       "auc": {k: {"reproduced": bool(v[0]), "detail": v[1]} for k, v in on_auc.items()}})
        claims[-1]["detail"] += (f" [final window; on the AUC of the whole run: executed "
                                 f"{mark[bool(on_auc['executed'][0])]}, evaluated "
                                 f"{mark[bool(on_auc['evaluated'][0])]}]")
        soap = np.array([r["baseline_returns"] for r in runs["soap"]], dtype=float)
        soap_eval = np.array([r["eval_baseline_returns"] for r in runs["soap"]], dtype=float)
        x = np.asarray(runs["soap"][0]["eval_episodes"], dtype=float)
        k = max(1, min(5, steps // 10))
        base_ex = np.array([r["baseline_returns"] for r in runs["baseline"]], dtype=float)
        base_ev = np.array([r["eval_baseline_returns"] for r in runs["baseline"]], dtype=float)
        claims.append({
            "figure": "7a",
            "text": "the SOAP curve first decreases (more than the baseline's), then improves",
            **_on_both({"executed": _dip_then_rise(soap, base_ex, np.arange(1, steps + 1), k, exp.window,
                                                   steps),
                        "evaluated": _dip_then_rise(soap_eval, base_ev, x, 1, exp.window, steps)}),
        })
        # Fig. 7b: the learned return follows the baseline return episode by episode
        # ("excepting the first episodes"): correlation over episodes after the first window.
        w = exp.window
        cors = [_pearson(np.asarray(r["baseline_returns"][w:]), np.asarray(r["learned_returns"][w:]))
                for r in runs["soap"]]
        finite = [c for c in cors if np.isfinite(c)]
        med = float(np.median(finite)) if finite else float("-inf")
        shown = cors[0]
        claims.append({
            "figure": "7b",
            "text": "the learned (SOAP) reward tracks the improvements the baseline reward measures",
            "reproduced": bool(med >= TRACKING_CORRELATION),
            # The paper's Fig. 7b is executed episodes scored by both rewards: no evaluated check.
            "reproduced_evaluated": None,
            "detail": f"Pearson r between the SOAP and the baseline return per episode after episode "
                      f"{exp.window}: median {med:.2f} over {len(finite)} SOAP runs (needs >= "
                      f"{TRACKING_CORRELATION}), {shown:.2f} in the run shown",
        })
        # JSON has no NaN: a run whose returns never changed has no correlation.
        fig7 = {"soap_correlations": [c if np.isfinite(c) else None for c in cors], "shown_run": 0}
    return {"curves": curves, "teaching": teach_rows, "soap_centre": centre, "soap_valleys": valley,
            "claims": claims,
            "fig7b": fig7, "finals": finals, "holding_still_return": hold, "reward_checks": reward_checks,
            "reirl_equals_reirlp": same}


def _on_both(verdicts: dict[str, tuple[bool, str]]) -> dict[str, Any]:
    """A claim's fields from its verdicts on the executed and the evaluated curve."""
    return {"reproduced": bool(verdicts["executed"][0]), "detail": verdicts["executed"][1],
            "reproduced_evaluated": bool(verdicts["evaluated"][0]),
            "detail_evaluated": verdicts["evaluated"][1]}


def early_dips(values: np.ndarray, x: np.ndarray, k: int, episodes: int) -> np.ndarray:
    """Per run: its first point minus the minimum of its k-point moving average in the first third.

    The start is the raw first point (not a moving average, which would begin at the dip it is
    meant to find); positive: the run got worse before it got better.
    """
    v = np.asarray(values, dtype=float)
    smooth = np.stack([np.convolve(r, np.ones(k) / k, mode="valid") for r in v])
    xs = np.asarray(x, dtype=float)[k - 1:]
    early = xs <= max(xs[0], episodes / 3)
    return v[:, 0] - smooth[:, early].min(axis=1)


def _dip_then_rise(values: np.ndarray, baseline: np.ndarray, x: np.ndarray, k: int, window: int,
                   episodes: int) -> tuple[bool, str]:
    """"First decreases, later improved with high rate", relative to the baseline's curve.

    Exploration alone makes every curve dip below an unperturbed first episode, so the dip
    must be SOAP's own: its runs' early dips (`early_dips`) exceed the baseline runs'
    (one-sided Welch, as "outperforms"), and its mean over the final ``window`` episodes lies
    above its start.
    """
    from soaprl.experiments.claims import greater

    dips = {"soap": early_dips(values, x, k, episodes), "baseline": early_dips(baseline, x, k, episodes)}
    deeper, detail = greater(dips, "soap", "baseline")
    start = float(values[:, 0].mean())
    end = float(values.mean(axis=0)[x >= episodes - window].mean())
    detail = (f"early dip below the first point ({k}-point moving average, first third): SOAP "
              f"{dips['soap'].mean():.0f}, baseline {dips['baseline'].mean():.0f} ({detail}); SOAP start "
              f"{start:.0f}, end {end:.0f}")
    return bool(deeper and end > start), detail


# --- figures and report -----------------------------------------------------------------------


def plot_fig6(reward_path: Path, stem: Path) -> list[Path]:
    """Fig. 6: the SOAP reward over the image plane, surface and top view (PNG and SVG)."""
    from matplotlib.patches import Rectangle

    from soaprl.objectives.landscape import plot_landscape
    from soaprl.objectives.reward import LinearReward

    fig = plot_landscape(LinearReward.load(reward_path), ("x", "y"))
    top = fig.axes[1]
    # The observation is clipped to the frame: outside the rectangle is extrapolation.
    top.add_patch(Rectangle((-1, -1), 2, 2, fill=False, ec="white", ls="--", lw=1.0))
    for x, y in via_point_image_positions():
        top.plot([x], [y], marker="x", color="red", ms=7)
    top.invert_yaxis()  # image y grows downward, as the camera shows it
    fig.suptitle("Fig. 6: SOAP reward over the image plane (frame dashed, via points as seen from home x)")
    from soaprl.experiments.figures import save_figure

    return save_figure(fig, stem)


def plot_fig7b(run: dict[str, Any], stem: Path) -> list[Path]:
    """Fig. 7b: one SOAP-driven run, baseline return on top, learned return below."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 5.0))
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, sharex=True)
    x = np.arange(1, len(run["baseline_returns"]) + 1)
    top.plot(x, run["baseline_returns"], color="tab:gray", lw=1.4)
    top.set_ylabel("baseline return (eq. 8)")
    top.set_title("Fig. 7b: one RL run driven by the SOAP reward")
    bottom.plot(x, run["learned_returns"], color="tab:blue", lw=1.4)
    bottom.set_ylabel("SOAP return")
    bottom.set_xlabel("episodes")
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    from soaprl.experiments.figures import save_figure

    return save_figure(fig, stem)


def write_figures(out: Path, analysis: dict[str, Any], teaching_dirs: dict[int, Path],
                  teaching: dict[int, dict[str, Any]], runs: dict[str, list[dict[str, Any]]],
                  figures: Iterable[str]) -> None:
    """Write the chosen figures into ``out``."""
    from soaprl.experiments.figures import CurveData, plot_curves

    figures = set(figures)
    if "6" in figures:
        seed = min(teaching)
        plot_fig6(teaching_dirs[seed] / teaching[seed]["rewards"]["soap"], out / "fig6")
    if "7" in figures and runs:
        data = [CurveData(name, LABELS[name], name, False,
                          np.array([r["baseline_returns"] for r in rows], dtype=float))
                for name, rows in runs.items()]
        evaluated = [CurveData(name, LABELS[name], name, False,
                               np.array([r["eval_baseline_returns"] for r in rows], dtype=float),
                               x=np.asarray(rows[0]["eval_episodes"], dtype=float))
                     for name, rows in runs.items()]
        # Bands unclipped: mean +- std as measured (the figure says so).
        plot_curves(data, out / "fig7a", title="Fig. 7a: transfer to the locked arm (A3 + A6)",
                    ylabel="return (eq. 8)", evaluated=evaluated)
        plot_fig7b(runs["soap"][0], out / "fig7b")


def _report(exp: VisualServoExperiment, a: dict[str, Any], figures: Sequence[str], seconds: float,
            backend: str, n_ok: int, n_all: int) -> str:
    from soaprl._version import __version__
    from soaprl.engine import ENGINE_VERSION
    from soaprl.experiments.report import PAPER_CURVE_NOTE
    from soaprl.tasks.visual_servo.rollout import VS_ROLL_OUT_START, VS_SEARCH_OPTIONS

    options = {**VS_SEARCH_OPTIONS[exp.policy][exp.method], **exp.search_options}
    anchor = VS_ROLL_OUT_START[exp.policy] if exp.roll_out_start is None else exp.roll_out_start
    lines = [
        "# Visual servoing: the paper's experiments (section IV-B)", "",
        f"**{n_ok} of {n_all} claims reproduced on the executed episodes; of the "
        f"{sum(c['reproduced_evaluated'] is not None for c in a['claims'])} checked on the evaluated mean "
        f"policy too, {sum(bool(c['reproduced_evaluated']) for c in a['claims'])} hold there.**", "",
        f"soaprl {__version__}, engine {ENGINE_VERSION}; teacher `{exp.teacher}` with seeds "
        f"{list(exp.teacher_seeds)}; "
        f"{exp.runs} runs x {exp.episodes} episodes per reward (runs spread evenly over the teacher "
        f"seeds, run j of every reward with RL seed [{exp.rl_seed}, j]); policy search `{exp.method}` "
        f"{json.dumps(options, sort_keys=True)} over the `{exp.policy}` policy parameterization from a "
        f"zero policy{' (rolled out unperturbed as the first episode)' if anchor else ''} on the locked arm "
        "(A1 + A4 locked, A3 + A6 active); backend "
        f"`{backend}`; wall time {seconds:.0f} s.", "",
        "Two learning curves per run: the **executed** exploration episodes and the **evaluated** "
        f"mean policy of the search without exploration, every {exp.window} episodes. "
        f"Final performance = mean over runs of each run's mean baseline return (eq. 8) over the last "
        f"{exp.window} episodes (executed), or over the evaluations in those episodes (evaluated; +- std "
        "over runs); the mean tracking error is -return / (100 x 600). "
        "Returns are negative, so '% of baseline' is also the tracking error relative to the baseline "
        "reward's curve: below 100% is better. A run has *improved* when its last "
        f"{exp.window} episodes' mean return beats its first {exp.window}' by at least "
        f"{100 * exp.improve_margin:.0f}% of the latter's magnitude. A claim is marked reproduced when "
        "the numbers meet the stated check; \"highest\" also needs a one-sided Welch t-test over the "
        "runs' final returns at p < 0.05.", "", PAPER_CURVE_NOTE, "",
        "## Teaching stage (A1 + A4)", "",
        "Two SOAP runs per teacher seed, w chained; the ratio is a mean tracking error over the "
        "reference IBVS controller's on the same joints (taught: within "
        f"{TAUGHT_FACTOR:g}x). 'last episode' is the final taught episode, 'policy' the final policy "
        "on a fresh episode without the teacher.", "",
        "| teacher seed | episodes run 1 | episodes run 2 | last episode (run 1 / 2) | policy (run 1 / 2) "
        "| within 2x |", "|---|---|---|---|---|---|",
    ]
    for t in a["teaching"]:
        ok = all(r <= TAUGHT_FACTOR for r in t["policy_ratio"] + t["last_episode_ratio"])
        lines.append(
            f"| {t['seed']} | {t['episodes'][0]} | {t['episodes'][1]} | "
            f"{t['last_episode_ratio'][0]:.2f}x / {t['last_episode_ratio'][1]:.2f}x | "
            f"{t['policy_ratio'][0]:.2f}x / {t['policy_ratio'][1]:.2f}x | {'yes' if ok else 'no'} |")
    ref = a["teaching"][0]["reference_error"]
    lines += ["", f"The paper's person needed 17 and 23 episodes; reference error {ref:.4f}.", ""]
    zero = [f"{n} (seed {t['seed']})" for t in a["teaching"] for n in t["zero_rewards"]]
    if zero:
        lines += [f"Learned rewards that are identically zero (the learner's optimum is w = 0, so RL "
                  f"with them has no signal): {', '.join(zero)}.", ""]
    lines += ["## Learned rewards: do they point at the image centre?", "",
              "Over the frame (61 x 61 grid): the centre's percentile among the reward's values and "
              "where it peaks; on the locked arm (A3 + A6): how much more reward per step the reference "
              "IBVS's tracking episode earns than holding still, and than keeping the target at the best "
              "point of the frame's edge (where a lost target is reported), as a fraction of the "
              "reward's range. A negative margin means the reward prefers that behaviour to tracking. "
              f"REIRL/REIRLp options (the same for every teacher seed): `{exp.learners or 'defaults'}`.", "",
              "| teacher seed | reward | eps_scale | centre's percentile | peak (x, y) | tracking - holding "
              "still | tracking - edge |", "|---|---|---|---|---|---|---|"]
    for s, checks in sorted(a["reward_checks"].items(), key=lambda kv: int(kv[0])):
        for name in (n for n in LABELS if n in checks):
            c = checks[name]
            eps = "-" if c["eps_scale"] is None else f"{c['eps_scale']:.3g}"
            peak = "zero reward" if c["zero"] else f"({c['peak_x']:+.2f}, {c['peak_y']:+.2f})"
            lines.append(f"| {s} | {LABELS[name]} | {eps} | {c['percentile']:.0f} | {peak} | "
                         f"{c['margin_over_holding']:+.3f} | {c['margin_over_edge']:+.3f} |")
    lines += ["", "REIRL's diagnostics (docs/objectives.md): is the primal feasible (experts within eps of "
              "the samples' hull), the effective sample size of the sample weights at the start and at "
              "the end of the ascent, the iterations run and why it stopped.", "",
              "| teacher seed | reward | feasible (gap) | effective samples, first -> last | iterations | "
              "final subgradient norm |", "|---|---|---|---|---|---|"]
    for s, checks in sorted(a["reward_checks"].items(), key=lambda kv: int(kv[0])):
        for name in (n for n in ("reirl", "reirlp", "reirl-abs", "reirlp-abs") if n in checks):
            d = checks[name].get("diagnostics")
            if not d:
                continue
            gap = "-" if d["hull_gap"] is None else f"{d['hull_gap']:.3g}"
            feasible = {True: "yes", False: "no"}.get(d["feasible"], "?")
            lines.append(f"| {s} | {LABELS[name]} | {feasible} ({gap}) | {d['ess_first']:.1f} -> "
                         f"{d['ess_last']:.2f} of {d['n_samples']} | "
                         f"{d['iterations']} ({d['stop_reason']}) | {d['subgradient_norm']:.3g} |")
    if a["reirl_equals_reirlp"]:
        lines += ["", "REIRL's and REIRLp's rewards are the same up to a positive factor for teacher seeds "
                  f"{', '.join(str(s) for s in a['reirl_equals_reirlp'])}: their RL runs on those seeds are "
                  "identical (the search's return transform ignores the reward's scale)."]
    lines.append("")
    claims = {c["figure"]: [] for c in a["claims"]}
    for c in a["claims"]:
        claims[c["figure"]].append(c)
    if "6" in figures:
        lines += ["## Fig. 6: the SOAP reward over the image plane", "", "![Fig. 6](fig6.png)", "",
                  "| teacher seed | reward at centre | max | min | centre's percentile |",
                  "|---|---|---|---|---|"]
        for s, c in sorted(a["soap_centre"].items(), key=lambda kv: int(kv[0])):
            lines.append(f"| {s} | {c['centre']:.2f} | {c['max']:.2f} | {c['min']:.2f} | "
                         f"{c['percentile']:.0f} |")
        lines += ["", "Claims of the paper (section IV-B):", ""]
        lines += [_claim_line(c) for c in claims.get("6", [])]
        lines.append("")
    if "7" in figures and a["curves"]:
        lines += ["## Fig. 7a: transfer learning curves, return measured with eq. 8", "",
                  "![Fig. 7a](fig7a.png)", "",
                  f"| reward | executed: final return | % of baseline | final tracking error | first "
                  f"{exp.window} episodes | evaluated: final return | % of baseline | final tracking error | "
                  "mean policy's error at the end | runs improved | runs beating holding still "
                  "(executed / evaluated) |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for name in LABELS:
            if name not in a["curves"]:
                continue
            c = a["curves"][name]
            pct = "-" if c["pct_of_baseline"] is None else f"{c['pct_of_baseline']:.0f}%"
            epct = "-" if c["eval_pct_of_baseline"] is None else f"{c['eval_pct_of_baseline']:.0f}%"
            lines.append(f"| {c['label']} | {c['final_mean']:.0f} +- {c['final_std']:.0f} | {pct} | "
                         f"{c['final_error']:.3f} | {c['first_mean']:.0f} ({c['first_error']:.3f}) | "
                         f"{c['eval_final_mean']:.0f} +- {c['eval_final_std']:.0f} | {epct} | "
                         f"{c['eval_final_error']:.3f} | "
                         f"{c['mean_policy_error']:.3f} | {c['improved_runs']}/{c['runs']} | "
                         f"{c['beats_holding_still']} / {c['eval_beats_holding_still']} of {c['runs']} |")
        seeds = list(next(iter(a["curves"].values()))["improved_by_teacher_seed"])
        lines += ["", "Runs improved and final tracking error by teacher seed (the baseline's runs use the "
                  "same RL seeds but no teacher):", "",
                  "| reward | " + " | ".join(f"seed {s}" for s in seeds) + " |",
                  "|---|" + "---|" * len(seeds)]
        for name in LABELS:
            if name in a["curves"]:
                c = a["curves"][name]
                cells = [f"{c['improved_by_teacher_seed'][s]}, {c['final_error_by_teacher_seed'][s]:.3f}"
                         for s in seeds]
                lines.append(f"| {c['label']} | " + " | ".join(cells) + " |")
        hold = a["holding_still_return"]
        lines += ["", f"Holding still (the zero policy the search starts from) gives return {hold:.0f} "
                  f"(tracking error {-hold / 60000:.3f}); the reference IBVS controller on A3 + A6 tracks "
                  "at 0.042.", "", "Claims of the paper (section IV-B):", ""]
        lines += [_claim_line(c) for c in claims.get("7a", [])]
        lines += ["", "## Fig. 7b: one SOAP-driven run measured by both rewards", "",
                  "![Fig. 7b](fig7b.png)", "", "Claims of the paper (section IV-B):", ""]
        lines += [_claim_line(c) for c in claims.get("7b", [])]
        lines.append("")
    lines += ["## Acceptance checks of issue 6", ""]
    ratios = [r for t in a["teaching"] for r in t["policy_ratio"] + t["last_episode_ratio"]]
    taught = all(r <= TAUGHT_FACTOR for r in ratios)
    lines.append(f"- {'met' if taught else 'NOT met'}: every teaching run ends within {TAUGHT_FACTOR:g}x "
                 "of the reference controller's tracking error (last episode and final policy)")
    need = int(np.ceil(0.9 * exp.runs))
    for name in REWARDS:  # issue 6's checks are about the paper's curves
        if name in a["curves"]:
            c = a["curves"][name]
            ok = c["improved_runs"] >= need
            lines.append(f"- {'met' if ok else 'NOT met'}: {c['label']}: {c['improved_runs']} of "
                         f"{c['runs']} runs improved (needs {need})")
    lines.append("")
    return "\n".join(lines)


def _claim_line(c: dict[str, Any]) -> str:
    mark = "reproduced" if c["reproduced"] else "NOT reproduced"
    if c.get("reproduced_evaluated") is None:
        return f"- **{mark}**: {c['text']} ({c['detail']})"
    emark = "reproduced" if c["reproduced_evaluated"] else "NOT reproduced"
    return (f"- **{mark} / {emark}** (executed / evaluated): {c['text']} (executed: {c['detail']}; "
            f"evaluated: {c['detail_evaluated']})")


def experiment_of(config: Any) -> VisualServoExperiment:
    """The analysis's settings from an `ExperimentConfig`."""
    study = dict(config.study)
    unknown = sorted(set(study) - {"policy", "window", "improve_margin"})
    if unknown:
        raise SoaprlError(f"{config.name}: [study] unknown key {unknown[0]!r} "
                          "(policy, window, improve_margin)")
    t, rl = config.teaching, config.rl
    exp = VisualServoExperiment(
        teacher=t.teacher, teacher_seeds=tuple(t.seeds), max_episodes=tuple(t.max_episodes),
        runs=rl.runs, episodes=rl.episodes, method=rl.method, search_options=dict(rl.search),
        roll_out_start=rl.roll_out_start, learners=dict(t.learners), rl_seed=rl.seed,
        rewards=tuple(c.reward for c in config.curves) or REWARDS, **study,
    )
    return check_experiment(exp)


def check_experiment(exp: VisualServoExperiment) -> VisualServoExperiment:
    """Refuse, in one line, settings the study cannot run."""
    from soaprl.tasks.visual_servo.rollout import VS_SEARCH_OPTIONS

    if exp.runs < 1 or exp.episodes < 2 * exp.window or not exp.teacher_seeds:
        raise SoaprlError("visual-servo: runs >= 1, episodes >= 2 x window and a teacher seed are required")
    if exp.policy not in VS_SEARCH_OPTIONS or exp.method not in VS_SEARCH_OPTIONS[exp.policy]:
        raise SoaprlError(f"visual-servo: unknown policy {exp.policy!r} or search method {exp.method!r}")
    missing = [n for n in REWARDS if n not in exp.rewards]
    unknown = [n for n in exp.rewards if n not in LABELS]
    if missing or unknown or len(set(exp.rewards)) != len(exp.rewards):
        raise SoaprlError(f"visual-servo: the curves are the paper's {', '.join(REWARDS)} (each once), "
                          f"then any of {', '.join(VARIANTS)}; got {', '.join(exp.rewards)}")
    return exp


def config_of(exp: VisualServoExperiment, figures: Sequence[str] = FIGURES) -> Any:
    """The experiment config of the study with settings ``exp`` (RL curves only with Fig. 7)."""
    from soaprl.experiments.config import Curve, ExperimentConfig, RLStage, TeachingStage
    from soaprl.tasks.visual_servo.rollout import VS_ROLL_OUT_START, VS_SEARCH_OPTIONS

    check_experiment(exp)
    anchor = VS_ROLL_OUT_START[exp.policy] if exp.roll_out_start is None else exp.roll_out_start
    search = {**VS_SEARCH_OPTIONS[exp.policy][exp.method], **exp.search_options}
    curves = (tuple(Curve(reward=name, scenario="locked-arm") for name in exp.rewards)
              if "7" in figures else ())
    return ExperimentConfig(
        name="visual-servo-paper", task="visual-servo", figure=",".join(figures),
        title="transfer to the locked arm", curves=curves,
        teaching=TeachingStage(teacher=exp.teacher, seeds=tuple(exp.teacher_seeds),
                               max_episodes=tuple(exp.max_episodes), run_seeds="distinct",
                               learners=dict(exp.learners)),
        rl=RLStage(runs=exp.runs, episodes=exp.episodes, method=exp.method, eval_every=max(1, exp.window),
                   seed=exp.rl_seed, search=search, roll_out_start=bool(anchor),
                   rollout_options={"policy": exp.policy}),
        study={"policy": exp.policy, "window": exp.window, "improve_margin": exp.improve_margin},
    )


def _runs_of(result: Any) -> dict[str, list[dict[str, Any]]]:
    runs = {}
    for c in result.curves:
        episodes = c.env_returns.shape[1]
        x = evaluation_points(episodes, result.config.rl.eval_every)
        runs[c.curve.reward] = [run_view({"env_returns": c.env_returns[j].tolist(),
                                          "returns": c.returns[j].tolist(),
                                          "eval_env_returns": c.eval_env_returns[j].tolist(),
                                          "eval_episodes": list(x)})
                                for j in range(c.env_returns.shape[0])]
    return runs


def write_study_report(results: Sequence[Any], out: Path, *, seconds: float, backend: str,
                       figures: Sequence[str] = (), stats: dict[str, Any] | None = None,
                       quick: bool = False) -> dict[str, Any]:
    """The task's report hook ([`soaprl.task.Task.report`][soaprl.task.Task.report]): figures 6-7,
    `report.md`, `summary.json`."""
    from soaprl._version import __version__
    from soaprl.engine import ENGINE_VERSION

    (result,) = results
    exp = experiment_of(result.config)
    chosen = [f for f in (figures or result.config.figure.split(",")) if f]
    for f in chosen:
        if f not in FIGURES:
            raise SoaprlError(f"unknown figure {f!r} for visual-servo; choose from {', '.join(FIGURES)}")
    dirs = {s: Path(r["dir"]) for s, r in result.teaching.items()}
    teaching = {s: teaching_view(r, dirs[s]) for s, r in result.teaching.items()}
    runs = _runs_of(result) if "7" in chosen else {}
    analysis = analyse(exp, teaching, runs)
    out.mkdir(parents=True, exist_ok=True)
    write_figures(out, analysis, dirs, teaching, runs, chosen)
    n_ok = sum(bool(c["reproduced"]) for c in analysis["claims"])
    n_eval = sum(bool(c.get("reproduced_evaluated")) for c in analysis["claims"])
    n_all = len(analysis["claims"])
    (out / "report.md").write_text(_report(exp, analysis, chosen, seconds, backend, n_ok, n_all))
    summary = {
        "kind": "soaprl-reproduction", "task": "visual-servo", "soaprl_version": __version__,
        "engine": ENGINE_VERSION, "quick": bool(quick), "seconds": seconds, "backend": backend,
        "figures": chosen,
        "claims_reproduced": n_ok, "claims_reproduced_evaluated": n_eval, "claims": n_all,
        "experiment": exp.to_dict(),
        "config": result.config.to_dict(), "stats": stats or {},
        "analysis": analysis, "out": str(out), "report": str(out / "report.md"),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=False, default=float))
    return summary


def reproduce_visual_servo(
    out: Path,
    quick: bool = False,
    backend: str = "local",
    address: str | None = None,
    workers: int | None = None,
    figures: Sequence[str] | None = None,
    *,
    experiment: VisualServoExperiment | None = None,
    progress: Any = None,
) -> dict[str, Any]:
    """Run (or finish) the study into ``out`` through the generic sweep; figures, report, summary.

    The settings are the built-in config's (``configs/visual-servo-paper[-quick].toml``) unless
    ``experiment`` gives others; ``figures`` picks among ``6`` and ``7`` (default both; Fig. 6
    alone needs no RL).
    """
    from soaprl.executors import make_executor
    from soaprl.experiments.config import builtin_config
    from soaprl.experiments.sweep import run_sweep

    chosen = list(figures or FIGURES)
    for f in chosen:
        if f not in FIGURES:
            raise SoaprlError(f"unknown figure {f!r} for visual-servo; choose from {', '.join(FIGURES)}")
    if experiment is None:
        name = "visual-servo-paper" + ("-quick" if quick else "")
        experiment = experiment_of(builtin_config(name, "visual-servo"))
    config = config_of(experiment, chosen)
    out = Path(out)
    executor = make_executor(backend, workers=workers, address=address)
    t0 = time.time()
    stats: dict[str, Any] = {}
    try:
        results = run_sweep([config], out, executor, progress=progress, stats=stats)
    finally:
        executor.close()
    return write_study_report(results, out, seconds=time.time() - t0, backend=backend, figures=chosen,
                              stats=stats, quick=quick)


__all__ = [
    "FULL",
    "QUICK",
    "VisualServoExperiment",
    "analyse",
    "improved_runs",
    "reproduce_visual_servo",
    "reward_signal",
    "config_of",
    "experiment_of",
    "write_study_report",
    "teaching_runs",
    "teaching_view",
    "run_view",
]
