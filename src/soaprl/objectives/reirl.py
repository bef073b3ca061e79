"""Relative Entropy IRL (Boularias, Kober & Peters 2011) on taught episodes, and REIRLp.

Model: P(zeta) is proportional to Q(zeta) exp(theta . f(zeta)) over trajectories; theta
maximizes the dual

    g(theta) = theta . f_hat - ln sum_j Q_j exp(theta . f_j) - sum_i eps_i |theta_i|

where f_hat is the experts' mean feature count and the sum runs over the sampled
(non-expert) trajectories. Boularias et al. weight each sample by Q/pi, pi the sampling
distribution; the taught episodes come from ever-changing policies whose pi is not known,
so pi is taken uniform over the samples (as the paper's reference implementation [25] does).

Data (per session): the final episode is an expert, zeta_0 .. zeta_{E-1} are samples.
REIRL takes Q uniform; REIRLp takes Q_j = Rank_j / sum Rank from the cumulative
preferences of eqs. 6-7 (p_0 = 0), ranked within each session and normalized over all
samples pooled, so that all-zero preferences give exactly REIRL.

Features are the length-normalized counts f = Phi / T_ref (see
`soaprl.objectives.learners.trajectory_features`); the reward per step is then
(theta / T_ref) . phi(s), stored as w = theta, scale = 1 / T_ref.

eps_i (Hoeffding, per trajectory, as Boularias et al. 2011 derive it): an expert's raw
feature count Phi_i(zeta) is a sum of at most H per-step features phi_i(s) each lying in
[a_i, b_i], so it lies in a range of width H (b_i - a_i); for the mean of n independent
experts Hoeffding's inequality gives P(f_hat_i - E f_i >= t) <= exp(-2 n t^2 / (H (b_i - a_i))^2).
Setting the right-hand side to 1 - delta gives

    eps_i = (b_i - a_i) x H x sqrt(-ln(1 - delta) / (2 n))

(divided by T_ref for the normalized counts), the form of Boularias et al. and of the public
transcription in irl_benchmark's relent.py (gamma = 1 there: the discounted horizon is H).
n = the number of experts (one per session), H = the longest expert episode, [a_i, b_i] = the
range of phi_i over every recorded step. ``delta`` (0.05, irl_benchmark's default) is what
Boularias et al. call the confidence: each one-sided bound holds with probability at least
delta, and a larger delta widens eps. ``eps_scale`` (default 1: the bound itself) multiplies
it; a study must use one value for all its teacher seeds.

Solver: ascent on the dual with the smooth part's gradient and the L1 term by its proximal
map (soft-thresholding), step 1/L with L a bound on the curvature of ln Z. Plain
subgradient steps zig-zag around theta_i = 0 and never reach a small subgradient; the
proximal step keeps exact zeros and makes the minimal-norm subgradient a usable stopping
test. It stops when that norm falls below ``tol`` (relative to its value at theta = 0), when
theta stops moving, when P over the samples has settled (below), or after ``max_iter``
iterations; the reason, the iterations and the final norm go into the reward's config.

No maximum: the primal (min KL(P || Q) with |E_P[f] - f_hat| <= eps, P on the samples) is
infeasible when the experts' features lie farther than eps from everything the samples can
mix, and then the dual grows without bound. With taught cart-pole episodes this is the rule:
the expert is the longest episode, so its normalized counts have more total mass than any
mixture of the shorter samples. Along the ascent P then concentrates on the few samples
closest to the experts (often one) and converges to a fixed distribution while |theta| grows
along a slowly turning ray and the subgradient tends to a nonzero constant. Once an iteration
changes P by less than ``p_tol`` in total variation the solver stops and reports ``settled``:
further steps would only sharpen P, not change which samples it rests on. In a dual with a
maximum P settles only at convergence, where the residual test fires first. The reward
metrics are scale-free, so only theta's direction matters.

Fixed budget (``solver = "fixed"``): as published REIRL code runs it (e.g. the
RelativeEntropyIRL classes of public IRL code bases: learning_rate = 0.01, max_iter = 100),
``fixed_iter`` plain subgradient steps theta += ``fixed_step`` x (f_hat - E_P[f] - eps sign(theta))
from theta = 0, no stopping test. In a dual without maximum this stops early on the ray, so P
has not collapsed yet; its weights are whatever that budget reaches.

Choosing eps from the teaching data alone (`heldout_log_likelihood`,
`select_eps_scale`): leave one session out, learn from the others, and score how likely
the left-out session's expert is among that session's episodes under P(zeta) proportional to
exp(R(zeta)) (the model REIRL fits). A zero reward scores ln(1 / episodes); a scale whose reward
explains held-out experts better scores higher. One scale for every teacher seed: the best
summed over seeds.

Diagnostics (``config["diagnostics"]`` of the reward, printed by ``learn-reward`` and
``inspect``): whether the primal is feasible, decided by a linear program (the smallest t >= 0
such that some mixture P of the samples has |E_P[f] - f_hat| <= eps + t; feasible iff t = 0),
the effective sample size 1 / sum_j P_j^2 of the sample weights along the iterations, the
iterations run, the final minimal-norm subgradient and how eps was derived.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.optimize import linprog

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, features_input
from soaprl.objectives.absorbing import resolve_horizon, split_weights
from soaprl.objectives.learners import check_sessions, trajectory_features
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session


@dataclass(frozen=True)
class ReirlConfig:
    """Settings of the REIRL dual ascent."""

    delta: float = 0.05
    """Confidence of the per-trajectory Hoeffding bounds eps_i, as Boularias et al. use it:
    each one-sided bound holds with probability at least delta (module docstring)."""
    eps_scale: float = 1.0
    """Multiplies every eps_i (1 = the bound itself, 0 turns the L1 term off). A study uses one
    value for all its teacher seeds: chosen per seed from the data, it would tune the baseline
    to its teaching."""
    max_iter: int = 5000
    """Iteration cap."""
    tol: float = 1e-6
    """Stop when the minimal-norm subgradient is below tol times its norm at theta = 0."""
    step_tol: float = 1e-12
    """Stop when an iteration moves theta by less than this times (1 + |theta|)."""
    p_tol: float = 1e-6
    """Stop when an iteration changes P over the samples by less than this in total
    variation (0 = never): past that point, in a dual without maximum, only |theta| grows."""
    absorbing: bool | None = None
    """Absorbing end of episode (None: as the sessions were taught, else the task's setting)."""
    solver: str = "proximal"
    """``proximal``: the ascent with stopping tests above; ``fixed``: ``fixed_iter`` plain
    subgradient steps of size ``fixed_step``, no stopping test (as published REIRL code runs)."""
    fixed_step: float = 0.01
    """Step size of the ``fixed`` solver."""
    fixed_iter: int = 100
    """Iterations of the ``fixed`` solver."""

    def __post_init__(self) -> None:
        if not 0.0 < self.delta < 1.0:
            raise SoaprlError(f"REIRL delta must be in (0, 1), got {self.delta}")
        if not (np.isfinite(self.eps_scale) and self.eps_scale >= 0):
            raise SoaprlError(f"REIRL eps_scale must be >= 0, got {self.eps_scale}")
        if self.max_iter < 1 or not self.tol > 0 or not self.step_tol >= 0:
            raise SoaprlError("REIRL needs max_iter >= 1, tol > 0, step_tol >= 0")
        if not self.p_tol >= 0:
            raise SoaprlError(f"REIRL p_tol must be >= 0, got {self.p_tol}")
        if self.solver not in ("proximal", "fixed"):
            raise SoaprlError(f"REIRL solver must be 'proximal' or 'fixed', got {self.solver!r}")
        if not self.fixed_step > 0 or self.fixed_iter < 1:
            raise SoaprlError("REIRL needs fixed_step > 0 and fixed_iter >= 1")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def logsumexp(x: np.ndarray) -> float:
    """ln sum exp(x) of a 1-D float64 array, in scipy.special.logsumexp's arithmetic.

    The same operations in the same order as scipy 1.17's (the maximal terms taken out of the
    sum, log1p of the rest), so the numbers are the same to the bit; scipy's array-API
    dispatch cost ~200 us per call, most of REIRL's time on long sessions.
    """
    x_max = x.max()
    at_max = x == x_max
    m = np.float64(np.count_nonzero(at_max))
    s = np.exp(np.where(at_max, -np.inf, x) - x_max).sum()
    if s != 0:
        s = s / m
    return float(np.log1p(s) + np.log(m) + x_max)


@dataclass(frozen=True)
class ReirlProblem:
    """The data of one REIRL dual: samples, their reference weights, experts, eps."""

    samples: np.ndarray
    """(n_samples, k) feature counts f_j of the non-expert trajectories."""
    log_q: np.ndarray
    """(n_samples,) ln Q_j, the reference distribution over the samples (sums to 1)."""
    f_hat: np.ndarray
    """(k,) mean feature count of the experts."""
    eps: np.ndarray
    """(k,) the L1 bounds eps_i >= 0."""

    def smooth(self, theta: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(theta . f_hat - ln Z, its gradient f_hat - E_P[f], the weights P over samples)."""
        logits = self.log_q + self.samples @ theta
        log_z = float(logsumexp(logits))
        p = np.exp(logits - log_z)
        return float(theta @ self.f_hat) - log_z, self.f_hat - p @ self.samples, p

    def value(self, theta: np.ndarray) -> float:
        """The dual g(theta)."""
        return self.smooth(theta)[0] - float(self.eps @ np.abs(theta))

    def gradient(self, theta: np.ndarray) -> np.ndarray:
        """A subgradient of g: f_hat - E_P[f] - eps sign(theta) (exact where theta_i != 0)."""
        return self.smooth(theta)[1] - self.eps * np.sign(theta)

    def residual(self, theta: np.ndarray, grad_smooth: np.ndarray) -> np.ndarray:
        """The minimal-norm subgradient of g at theta (zero exactly at a maximum)."""
        at_zero = theta == 0
        r = grad_smooth - self.eps * np.sign(theta)
        shrunk = np.sign(grad_smooth) * np.maximum(np.abs(grad_smooth) - self.eps, 0.0)
        return np.where(at_zero, shrunk, r)

    def lipschitz(self) -> float:
        """A bound on the curvature of ln Z: Cov_P(f) <= max_j |f_j - c|^2 for any c."""
        centred = self.samples - self.samples.mean(axis=0)
        return float(max(np.max(np.sum(centred * centred, axis=1)), 1e-300))


def solve_fixed(problem: ReirlProblem, config: ReirlConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """``fixed_iter`` subgradient steps of ``fixed_step`` from 0, no stopping test; theta, a report."""
    theta = np.zeros(problem.f_hat.shape[0])
    _, g, p = problem.smooth(theta)
    r0 = float(np.linalg.norm(problem.residual(theta, g)))
    ess = [effective_sample_size(p)]
    for _ in range(config.fixed_iter):
        theta = theta + config.fixed_step * (g - problem.eps * np.sign(theta))
        _, g, p = problem.smooth(theta)
        ess.append(effective_sample_size(p))
    return theta, _report(problem, theta, "fixed budget", config.fixed_iter, g, r0, config.fixed_step, ess)


def _report(problem: ReirlProblem, theta: np.ndarray, reason: str, it: int, g: np.ndarray, r0: float,
            step: float, ess: list[float]) -> dict[str, Any]:
    scores = problem.samples @ theta
    return {
        "reason": reason,
        "iterations": it,
        "subgradient_norm": float(np.linalg.norm(problem.residual(theta, g))),
        "initial_subgradient_norm": r0,
        "dual_value": problem.value(theta),
        "step": step,
        "theta_norm": float(np.linalg.norm(theta)),
        "nonzero": int(np.count_nonzero(theta)),
        # How many samples P really rests on: 1 means it collapsed onto the best sample.
        "effective_samples": ess[-1],
        "expert_margin": float(problem.f_hat @ theta - scores.max()),
        "ess_trace": thin_trace(ess),
    }


def solve_diagnostics(problem: ReirlProblem, report: Mapping[str, Any]) -> dict[str, Any]:
    """What every REIRL construction records of its dual: feasibility and how the ascent ended."""
    return {
        **primal_feasibility(problem),
        "iterations": report["iterations"],
        "stop_reason": report["reason"],
        "subgradient_norm": report["subgradient_norm"],
        "effective_samples": report["effective_samples"],
        "n_samples": int(problem.samples.shape[0]),
        "ess_per_iteration": report["ess_trace"],
    }


def solve_dual(problem: ReirlProblem, config: ReirlConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """Maximize the dual by proximal ascent (see the module docstring); theta and a report.

    With ``config.solver == "fixed"``: `solve_fixed` instead.
    """
    if config.solver == "fixed":
        return solve_fixed(problem, config)
    theta = np.zeros(problem.f_hat.shape[0])
    curvature = problem.lipschitz()
    _, g, p = problem.smooth(theta)
    r0 = float(np.linalg.norm(problem.residual(theta, g)))
    norm, it = r0, 0
    ess = [effective_sample_size(p)]
    if curvature <= 1e-300:
        # One sample, or samples with equal feature counts: ln Z is constant, the dual is
        # linear and has no finite maximum unless theta = 0 is one; nothing contrasts the
        # experts with anything, so the reward stays 0 (as the preference learners' without
        # a comparison) instead of a step of 1 / 0.
        return theta, _report(problem, theta, "no contrast (samples with equal feature counts)", 0, g,
                              r0, 0.0, ess)
    step = 1.0 / curvature
    reason = "converged" if r0 == 0.0 else "max_iter"
    while reason == "max_iter" and it < config.max_iter:
        it += 1
        x = theta + step * g
        new = np.sign(x) * np.maximum(np.abs(x) - step * problem.eps, 0.0)
        moved = float(np.linalg.norm(new - theta))
        theta, p_old = new, p
        _, g, p = problem.smooth(theta)
        ess.append(effective_sample_size(p))
        norm = float(np.linalg.norm(problem.residual(theta, g)))
        if norm <= config.tol * r0:
            reason = "converged"
        elif float(np.abs(p - p_old).sum()) < config.p_tol:
            reason = "settled"
        elif moved <= config.step_tol * (1.0 + float(np.linalg.norm(theta))):
            reason = "stalled"
    return theta, _report(problem, theta, reason, it, g, r0, step, ess)


def effective_sample_size(p: np.ndarray) -> float:
    """1 / sum_j p_j^2 of normalized weights p: n for uniform weights, 1 for a point mass."""
    return float(1.0 / np.sum(p * p))


#: At most this many (iteration, value) points of a per-iteration trace go into a reward file.
TRACE_POINTS = 200


def thin_trace(values: Sequence[float], points: int = TRACE_POINTS) -> list[list[float]]:
    """[[iteration, value], ...]: every iteration if there are few, else log-spaced ones.

    Always holds iteration 0 and the last; log spacing keeps the early iterations, where the
    weights change most, at full resolution.
    """
    n = len(values)
    if n <= points:
        idx = np.arange(n)
    else:
        idx = np.unique(np.concatenate([
            np.arange(min(n, points // 2)),
            np.geomspace(1, n - 1, points // 2).round().astype(int),
            [n - 1],
        ]))
    return [[int(i), float(values[i])] for i in idx]


def primal_feasibility(problem: ReirlProblem) -> dict[str, Any]:
    """Do the experts' features lie within eps of the samples' hull? (a linear program)

    Solves min t over (P, t) with P a distribution over the samples, t >= 0 and
    |P @ samples - f_hat| <= eps + t per feature. The primal of REIRL is feasible (and the
    dual has a maximum) iff t* = 0; t* is how far, in normalized feature-count units, the
    closest mixture of samples misses the eps box.
    """
    samples, f_hat, eps = problem.samples, problem.f_hat, problem.eps
    m, k = samples.shape
    c = np.zeros(m + 1)
    c[-1] = 1.0
    ones = np.ones((k, 1))
    a_ub = np.block([[samples.T, -ones], [-samples.T, -ones]])
    b_ub = np.concatenate([f_hat + eps, eps - f_hat])
    a_eq = np.concatenate([np.ones(m), [0.0]])[None, :]
    res = linprog(c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0],
                  bounds=[(0, None)] * (m + 1), method="highs")
    if not res.success:  # cannot happen for this always-feasible LP; say so rather than guess
        return {"primal_feasible": None, "hull_gap": None, "lp_status": res.message}
    gap = max(float(res.x[-1]), 0.0)
    # HiGHS's feasibility tolerance is ~1e-7; a gap below that is zero.
    return {"primal_feasible": bool(gap <= 1e-7), "hull_gap": gap,
            "hull_gap_over_mean_eps": gap / float(eps.mean()) if eps.mean() > 0 else None}


def hoeffding_eps(
    sessions: Sequence[Session], spec: RBFSpec, t_ref: int, config: ReirlConfig,
    horizon: int | None = None,
) -> np.ndarray:
    """eps_i = scale x (b_i - a_i) x H x sqrt(-ln(1 - delta) / (2 n)) / T_ref (module docstring).

    With an absorbing ``horizon`` the absorbing feature (1 on a padded step, 0 otherwise) is a
    last entry: its range is 1 when some episode ended early, else 0.
    """
    lo = np.full(spec.n_features, np.inf)
    hi = np.full(spec.n_features, -np.inf)
    for s in sessions:
        for ep in s.episodes:
            phi = spec.batch(features_input(spec, ep.states, ep.actions))
            lo = np.minimum(lo, phi.min(axis=0))
            hi = np.maximum(hi, phi.max(axis=0))
    if horizon is not None:
        padded = any(ep.length < horizon for s in sessions for ep in s.episodes)
        lo, hi = np.append(lo, 0.0), np.append(hi, 1.0 if padded else 0.0)
    horizon, n = eps_horizon_and_experts(sessions)
    bound = (hi - lo) * horizon * np.sqrt(-np.log(1.0 - config.delta) / (2.0 * n))
    return config.eps_scale * bound / t_ref


def eps_horizon_and_experts(sessions: Sequence[Session]) -> tuple[int, int]:
    """(H, n) of the bound: the longest expert episode and the number of experts."""
    return max(s.episodes[-1].length for s in sessions), len(sessions)


def preference_ranks(preferences: Sequence[int]) -> np.ndarray:
    """Rank_j of eq. 6 for the samples zeta_0 .. zeta_{E-1}, with p_0 forced to 0."""
    p = np.asarray(preferences, dtype=np.float64).copy()
    if p.size:
        p[0] = 0.0
    cum = np.cumsum(p)
    return cum + 1.0 - (cum.min() if cum.size else 0.0)


def build_problem(
    sessions: Sequence[Session], spec: RBFSpec, config: ReirlConfig, use_preferences: bool
) -> tuple[ReirlProblem, int]:
    """The REIRL (or REIRLp) dual of ``sessions``, and T_ref."""
    horizon = resolve_horizon(sessions, spec, config.absorbing)
    tf = trajectory_features(sessions, spec, horizon)
    samples = np.concatenate([f[:-1] for f in tf.features])
    experts = np.stack([f[-1] for f in tf.features])
    if use_preferences:
        ranks = np.concatenate(
            [preference_ranks([ep.preference for ep in s.episodes[:-1]]) for s in sessions]
        )
        q = ranks / ranks.sum()
    else:
        q = np.full(samples.shape[0], 1.0 / samples.shape[0])
    eps = hoeffding_eps(sessions, spec, tf.t_ref, config, horizon)
    return ReirlProblem(samples, np.log(q), experts.mean(axis=0), eps), tf.t_ref


class ReirlLearner:
    """REIRL: the final episode of each session is an expert, the others are samples."""

    name = "reirl"
    use_preferences = False

    def __init__(self, config: ReirlConfig | None = None) -> None:
        self.config = config or ReirlConfig()

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """Solve the dual; w = theta over length-normalized features, scale = 1 / T_ref."""
        task = check_sessions(sessions, spec)
        problem, t_ref = build_problem(sessions, spec, self.config, self.use_preferences)
        theta, report = solve_dual(problem, self.config)
        horizon, n_experts = eps_horizon_and_experts(sessions)
        diagnostics = {
            **solve_diagnostics(problem, report),
            "eps": {
                "rule": "per-trajectory Hoeffding (Boularias et al. 2011): scale x (b_i - a_i) x H x "
                        "sqrt(-ln(1 - delta) / (2 n)) / T_ref",
                "delta": self.config.delta, "scale": self.config.eps_scale,
                "horizon": horizon, "n_experts": n_experts,
                "mean": float(problem.eps.mean()), "max": float(problem.eps.max()),
            },
        }
        stop = {k: v for k, v in report.items() if k != "ess_trace"}
        horizon = resolve_horizon(sessions, spec, self.config.absorbing)
        theta, w_abs = split_weights(theta, horizon)
        return LinearReward(
            spec=spec,
            w=theta,
            w_abs=w_abs,
            horizon=horizon,
            task=task,
            method=self.name,
            scale=1.0 / t_ref,
            sessions=[s.content_hash for s in sessions],
            config={
                "learner": self.config.to_dict(),
                "normalization": f"feature counts divided by T_ref = {t_ref} steps "
                "(longest episode); scale = 1 / T_ref",
                "t_ref": t_ref,
                "experts": [f"{s.content_hash[:12]}:{s.episodes[-1].index}" for s in sessions],
                "n_samples": int(problem.samples.shape[0]),
                "reference": "ranks of eqs. 6-7" if self.use_preferences else "uniform",
                "q": np.exp(problem.log_q).tolist(),
                "eps_mean": float(problem.eps.mean()),
                "stop": stop,
                "diagnostics": diagnostics,
            },
        )


    def heldout_score(self, reward: LinearReward, spec: RBFSpec, held: Session) -> float:
        """ln P(``held``'s expert) among its session's episodes, P proportional to exp(R(zeta))."""
        returns = np.array([reward.episode_return(ep.states, actions=ep.actions) for ep in held.episodes])
        return float(returns[-1] - logsumexp(returns))


class ReirlpLearner(ReirlLearner):
    """REIRLp: REIRL with the reference distribution Q from the preference ranking."""

    name = "reirlp"
    use_preferences = True


#: The eps scales a study sweeps (x the derived Hoeffding bound; one value for every seed).
EPS_SCALES = (0.0, 0.03, 0.1, 0.25, 0.5, 1.0)


def heldout_log_likelihood(sessions: Sequence[Session], spec: RBFSpec, learner: Any) -> float:
    """Mean over sessions of ln P(left-out expert) among its session's episodes (teaching data only).

    Leave session i out, learn from the rest, and score P(zeta) proportional to exp(R(zeta))
    over session i's episodes (its samples and its expert, R the learned return). A zero reward
    scores ln(1 / episodes). The learner's ``heldout_score`` scores: the Boularias construction
    scores the expert against its own model's normaliser instead, over the held-out session's
    sampled rollouts. Needs at least two sessions.
    """
    return float(np.mean([score for score, _ in heldout_folds(sessions, spec, learner)]))


def heldout_folds(sessions: Sequence[Session], spec: RBFSpec, learner: Any) -> list[tuple[float, bool]]:
    """(held-out score, was the training fold's primal feasible) of each left-out session."""
    if len(sessions) < 2:
        raise SoaprlError("leave-one-session-out needs at least two sessions")
    out = []
    for i, held in enumerate(sessions):
        reward = learner.learn([s for j, s in enumerate(sessions) if j != i], spec)
        feasible = (reward.config.get("diagnostics") or {}).get("primal_feasible")
        out.append((learner.heldout_score(reward, spec, held), bool(feasible)))
    return out


def select_eps_scale(
    sessions_by_seed: Sequence[Sequence[Session]], spec: RBFSpec, config: ReirlConfig,
    use_preferences: bool = False, scales: Sequence[float] = EPS_SCALES, learner: Any = None,
    require_feasible: bool = False,
) -> dict[str, Any]:
    """The eps scale the teaching data picks, one for every seed: the best summed held-out score.

    Returns ``{"scales": [...], "scores": [[per seed] per scale], "chosen": scale}``; ties go to
    the larger scale (the sparser reward). ``learner`` (a learner whose ``config`` has an
    ``eps_scale``, e.g. `soaprl.objectives.reirl_boularias.BoulariasLearner`) replaces the
    paper's REIRL / REIRLp of ``config`` and ``use_preferences``. With ``require_feasible`` only
    the scales whose every training fold has a feasible primal (a dual with a maximum) compete:
    where the primal is infeasible the ascent's stopping point, not the model, sets |theta|,
    and a longer ascent only raises the held-out score of a separating direction (``feasible``
    gives the share of feasible folds per scale; none feasible: the largest scale).
    """
    from dataclasses import replace

    if learner is None:
        learner = (ReirlpLearner if use_preferences else ReirlLearner)(config)
    folds = [[heldout_folds(s, spec, type(learner)(replace(learner.config, eps_scale=float(k))))
              for s in sessions_by_seed] for k in scales]
    table = [[float(np.mean([f[0] for f in seed])) for seed in row] for row in folds]
    feasible = [float(np.mean([f[1] for seed in row for f in seed])) for row in folds]
    totals = [float(np.sum(row)) for row in table]
    allowed = [i for i in range(len(scales)) if not require_feasible or feasible[i] == 1.0]
    if not allowed:
        allowed = [int(np.argmax(scales))]
    best = max(allowed, key=lambda i: (round(totals[i], 12), scales[i]))
    return {"scales": [float(k) for k in scales], "scores": table, "feasible": feasible,
            "require_feasible": require_feasible, "chosen": float(scales[best])}
