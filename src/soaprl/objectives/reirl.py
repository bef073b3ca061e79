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
:func:`soaprl.objectives.learners.trajectory_features`); the reward per step is then
(theta / T_ref) . phi(s), stored as w = theta, scale = 1 / T_ref.

eps_i (Hoeffding): the expert feature count is a sum of N per-step features whose i-th
entry lies in a range of width b_i - a_i (observed over all recorded steps). Hoeffding's
bound on their mean, (b_i - a_i) sqrt(ln(2/delta) / (2N)), scaled back to the normalized
count, gives eps_i. (The bound over whole trajectories, with one expert per session, is
wider than the features' range and would force theta = 0.) ``eps_scale`` multiplies it.

Solver: ascent on the dual with the smooth part's gradient and the L1 term by its proximal
map (soft-thresholding), step 1/L with L a bound on the curvature of ln Z. Plain
subgradient steps zig-zag around theta_i = 0 and never reach a small subgradient; the
proximal step keeps exact zeros and makes the minimal-norm subgradient a usable stopping
test. It stops when that norm falls below ``tol`` (relative to its value at theta = 0), when
theta stops moving, when P over the samples has settled (below), or after ``max_iter``
iterations; the reason, the iterations and the final norm go into the reward's config.

No maximum: the primal (min KL(P || Q) with |E_P[f] - f_hat| <= eps, P on the samples) is
infeasible when the experts' features lie farther than eps from everything the samples can
mix, and then the dual grows without bound. With taught episodes this is the rule, not the
exception: the expert is the longest episode, so its normalized counts have more total
mass than any mixture of the shorter samples. Along the ascent P then concentrates on the
few samples closest to the experts (often one) and converges to a fixed distribution while
|theta| grows along a slowly turning ray and the subgradient tends to a nonzero constant.
Once an iteration changes P by less than ``p_tol`` in total variation the solver stops and
reports ``settled``: further steps would only sharpen P, not change which samples it
rests on. In a dual with a maximum P settles only at convergence, where the residual test
fires first. The reward metrics are scale-free, so only theta's direction matters.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy.special import logsumexp

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.learners import check_sessions, trajectory_features
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session


@dataclass(frozen=True)
class ReirlConfig:
    """Settings of the REIRL dual ascent."""

    delta: float = 0.05
    """Confidence of the Hoeffding bounds eps_i (each holds with probability 1 - delta)."""
    eps_scale: float = 0.25
    """Multiplies every eps_i (0 turns the L1 term off). At 1 the bound is wider than the gap
    between expert and samples when all episodes are equally long (the visual-servo task's
    fixed 600 steps) and REIRLp's optimum is theta = 0 for most teacher seeds; at 0.25 every
    seed gives a reward, and the cart-pole rewards barely move (EPIC to the baseline 0.418 -> 0.420
    over 10 teacher seeds)."""
    max_iter: int = 5000
    """Iteration cap."""
    tol: float = 1e-6
    """Stop when the minimal-norm subgradient is below tol times its norm at theta = 0."""
    step_tol: float = 1e-12
    """Stop when an iteration moves theta by less than this times (1 + |theta|)."""
    p_tol: float = 1e-6
    """Stop when an iteration changes P over the samples by less than this in total
    variation (0 = never): past that point, in a dual without maximum, only |theta| grows."""

    def __post_init__(self) -> None:
        if not 0.0 < self.delta < 1.0:
            raise SoaprlError(f"REIRL delta must be in (0, 1), got {self.delta}")
        if not (np.isfinite(self.eps_scale) and self.eps_scale >= 0):
            raise SoaprlError(f"REIRL eps_scale must be >= 0, got {self.eps_scale}")
        if self.max_iter < 1 or not self.tol > 0 or not self.step_tol >= 0:
            raise SoaprlError("REIRL needs max_iter >= 1, tol > 0, step_tol >= 0")
        if not self.p_tol >= 0:
            raise SoaprlError(f"REIRL p_tol must be >= 0, got {self.p_tol}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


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


def solve_dual(problem: ReirlProblem, config: ReirlConfig) -> tuple[np.ndarray, dict[str, Any]]:
    """Maximize the dual by proximal ascent (see the module docstring); theta and a report."""
    theta = np.zeros(problem.f_hat.shape[0])
    step = 1.0 / problem.lipschitz()
    _, g, p = problem.smooth(theta)
    r0 = float(np.linalg.norm(problem.residual(theta, g)))
    norm, it = r0, 0
    reason = "converged" if r0 == 0.0 else "max_iter"
    while reason == "max_iter" and it < config.max_iter:
        it += 1
        x = theta + step * g
        new = np.sign(x) * np.maximum(np.abs(x) - step * problem.eps, 0.0)
        moved = float(np.linalg.norm(new - theta))
        theta, p_old = new, p
        _, g, p = problem.smooth(theta)
        norm = float(np.linalg.norm(problem.residual(theta, g)))
        if norm <= config.tol * r0:
            reason = "converged"
        elif float(np.abs(p - p_old).sum()) < config.p_tol:
            reason = "settled"
        elif moved <= config.step_tol * (1.0 + float(np.linalg.norm(theta))):
            reason = "stalled"
    _, _, p = problem.smooth(theta)
    scores = problem.samples @ theta
    report = {
        "reason": reason,
        "iterations": it,
        "subgradient_norm": norm,
        "initial_subgradient_norm": r0,
        "dual_value": problem.value(theta),
        "step": step,
        "theta_norm": float(np.linalg.norm(theta)),
        "nonzero": int(np.count_nonzero(theta)),
        # How many samples P really rests on: 1 means it collapsed onto the best sample.
        "effective_samples": float(1.0 / np.sum(p * p)),
        "expert_margin": float(problem.f_hat @ theta - scores.max()),
    }
    return theta, report


def hoeffding_eps(
    sessions: Sequence[Session], spec: RBFSpec, t_ref: int, config: ReirlConfig
) -> np.ndarray:
    """eps_i from Hoeffding's bound on the experts' per-step features (module docstring)."""
    lo = np.full(spec.n_features, np.inf)
    hi = np.full(spec.n_features, -np.inf)
    for s in sessions:
        for ep in s.episodes:
            phi = spec.batch(ep.states)
            lo = np.minimum(lo, phi.min(axis=0))
            hi = np.maximum(hi, phi.max(axis=0))
    n_steps = sum(s.episodes[-1].length for s in sessions)
    per_expert = n_steps / len(sessions)
    bound = (hi - lo) * np.sqrt(np.log(2.0 / config.delta) / (2.0 * n_steps))
    return config.eps_scale * bound * per_expert / t_ref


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
    tf = trajectory_features(sessions, spec)
    samples = np.concatenate([f[:-1] for f in tf.features])
    experts = np.stack([f[-1] for f in tf.features])
    if use_preferences:
        ranks = np.concatenate(
            [preference_ranks([ep.preference for ep in s.episodes[:-1]]) for s in sessions]
        )
        q = ranks / ranks.sum()
    else:
        q = np.full(samples.shape[0], 1.0 / samples.shape[0])
    eps = hoeffding_eps(sessions, spec, tf.t_ref, config)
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
        return LinearReward(
            spec=spec,
            w=theta,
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
                "stop": report,
            },
        )


class ReirlpLearner(ReirlLearner):
    """REIRLp: REIRL with the reference distribution Q from the preference ranking."""

    name = "reirlp"
    use_preferences = True
