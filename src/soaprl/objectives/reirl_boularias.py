"""REIRL as Boularias, Kober & Peters (AISTATS 2011) define it, beside the paper's construction.

The paper's construction (`soaprl.objectives.reirl`, rewards ``reirl`` / ``reirlp``) takes the
session's own COACH episodes as the samples, with no sampling policy and no importance weights,
and undiscounted counts over episodes of different lengths. On the cart-pole the expert (the
only capped episode) then lies outside the samples' hull: the primal is infeasible, P collapses
onto one sample and REIRL = REIRLp. This module builds the dual the way Boularias et al. do and
solves it with the same solver (`soaprl.objectives.reirl.solve_dual`):

- **Samples**: ``samples`` fixed-horizon rollouts (``horizon`` steps, an episode that fails is
  padded with the absorbing state to the horizon) drawn from a *known* stochastic sampling
  policy, split evenly over the sessions and started from each session's teaching env:
  ``sampler = "taught"`` is the session's taught policy with Gaussian action noise truncated to
  the action box (std ``sigma``; None derives it from the RL's exploration, below), ``"uniform"``
  draws every action uniformly in the box.
- **Importance weights**: Q(tau) / pi(tau), pi the sampling policy. ``reference = "uniform"``
  is Boularias et al.'s Q (the dynamics times the uniform action policy: the dynamics cancel,
  the weight is prod_t U(a_t) / pi(a_t | s_t) over the steps before the end); ``"sampling"``
  takes Q = pi (every weight 1: the relative entropy is measured from the noisy taught policy).
  Over hundreds of steps the uniform reference's per-step ratios multiply into weights whose
  effective sample size is ~1 (reported as ``reference_ess_uniform`` either way).
- **Feature counts**: discounted and normalised, f(tau) = sum_{t<H} gamma^t [phi(s_t), 0 or the
  absorbing 1] / sum_{t<H} gamma^t, so every trajectory has the same mass whatever its length
  (``gamma = 1``: the per-step mean over the horizon). The experts (each session's last episode)
  are cut to the same horizon.
- **eps**: Boularias et al.'s Hoeffding bound for normalised counts, (b_i - a_i) x
  sqrt(-ln(1 - delta) / (2 n)) (n experts, [a_i, b_i] the range of phi_i over every step seen),
  times ``eps_scale``; `soaprl.objectives.reirl.select_eps_scale` picks the scale by held-out
  likelihood on the sessions alone (``heldout_scores`` scores with these counts).

REIRLp (``reirlp-boularias``) gets the same rollouts plus the ranked COACH episodes: a rollout
keeps its normalised importance weight, a COACH episode the weight Rank_j / mean Rank (eqs. 6-7),
so an episode of average rank counts as much as an average rollout.

The learned reward pays theta . phi(s) per step and theta_abs per absorbing step up to the
task's step cap (the RL's undiscounted return; only theta's direction matters to PoWER's
return transform). Randomness: one `numpy.random.Generator` from ``seed`` (or passed to
``learn``), so a reward is a function of its sessions and config.

``sigma = None``: the RL explores in parameter space with std sigma_theta = PoWER's sigma (the
task's setting, else `soaprl.rl.search.PowerConfig`'s 3.0); with a = theta . f(s) that is an
action std of sigma_theta |f(s)|, so sigma = sigma_theta x the RMS of |f(s)| over the experts'
states (0.28 on the cart-pole), drawn per step instead of per episode. The RL's reuse curves
start at `soaprl.rl.training.REUSE_EXPLORATION` (0.3) x that: rollouts at that noise (0.084)
stay so close to one another that no mixture of them comes within eps of the experts unless
eps is so wide that theta = 0 fits (measured on the five committed teacher seeds:
docs/claims.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from scipy import special

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.absorbing import resolve_horizon
from soaprl.objectives.learners import check_sessions
from soaprl.objectives.reirl import (
    ReirlConfig,
    ReirlProblem,
    effective_sample_size,
    logsumexp,
    preference_ranks,
    solve_diagnostics,
    solve_dual,
)
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Episode, Session


@dataclass(frozen=True)
class BoulariasConfig:
    """Settings of REIRL on sampled rollouts (module docstring)."""

    samples: int = 40
    """Rollouts of the sampling policy, split evenly over the sessions."""
    horizon: int = 1000
    """Fixed horizon H of every trajectory (rollouts, experts, COACH episodes)."""
    gamma: float = 0.99
    """Discount of the feature counts (1: per-step normalised counts)."""
    sampler: str = "taught"
    """``taught``: each session's taught policy with truncated-Gaussian action noise; ``uniform``."""
    sigma: float | None = None
    """Action-noise std of the ``taught`` sampler (None: from the RL's reuse exploration)."""
    reference: str = "sampling"
    """Q of the importance weights Q / pi: ``sampling`` (Q = pi, weights 1) or ``uniform``."""
    seed: int = 0
    """Seed of the rollouts' Generator."""
    eps_scale: float = 1.0
    """Multiplies the Hoeffding eps (one value for every teacher seed)."""
    delta: float = 0.05
    """Confidence of the Hoeffding bound (as `ReirlConfig.delta`)."""
    max_iter: int = 100_000
    """Iteration cap of the dual ascent. The feasible duals of the cart-pole's sessions need
    23,000-52,000 proximal steps to settle (teacher seeds 0-4, measured); at the paper
    construction's cap of 5000 the weights had half their final norm and a cosine of 0.85-0.99
    to them. A solve stays a few seconds."""
    tol: float = 1e-6
    """Relative subgradient tolerance of the ascent (`ReirlConfig.tol`)."""

    def __post_init__(self) -> None:
        if self.samples < 1 or self.horizon < 1:
            raise SoaprlError("REIRL (Boularias) needs samples >= 1 and horizon >= 1")
        if not 0.0 < self.gamma <= 1.0:
            raise SoaprlError(f"REIRL (Boularias) gamma must be in (0, 1], got {self.gamma}")
        if self.sampler not in ("taught", "uniform"):
            raise SoaprlError("REIRL (Boularias) sampler must be 'taught' or 'uniform', "
                              f"got {self.sampler!r}")
        if self.reference not in ("sampling", "uniform"):
            raise SoaprlError("REIRL (Boularias) reference must be 'sampling' or 'uniform', "
                              f"got {self.reference!r}")
        if self.sigma is not None and not (np.isfinite(self.sigma) and self.sigma > 0):
            raise SoaprlError(f"REIRL (Boularias) sigma must be > 0, got {self.sigma}")
        self.solver()  # eps_scale, delta, max_iter, tol checked where the solver defines them

    def solver(self) -> ReirlConfig:
        """The `ReirlConfig` of the shared dual ascent."""
        return ReirlConfig(delta=self.delta, eps_scale=self.eps_scale, max_iter=self.max_iter,
                           tol=self.tol, absorbing=True)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def discount_weights(horizon: int, gamma: float) -> np.ndarray:
    """gamma^t for t < H, divided by their sum (the weights of a normalised count)."""
    g = gamma ** np.arange(horizon, dtype=np.float64)
    return g / g.sum()


def discounted_counts(spec: RBFSpec, states: np.ndarray, horizon: int, gamma: float) -> np.ndarray:
    """f(tau) = sum_{t<H} g_t [phi(s_t), 0] + sum_{T<=t<H} g_t [0, 1] with g = `discount_weights`.

    T = the recorded steps (cut to H); the last entry is the absorbing state's share.
    """
    g = discount_weights(horizon, gamma)
    t = min(len(states), horizon)
    counts = g[:t] @ spec.batch(np.asarray(states)[:t])
    return np.append(counts, g[t:].sum())


@dataclass(frozen=True)
class Rollout:
    """One sampled trajectory and the log-densities of its actions."""

    states: np.ndarray
    """(T, state) the states visited (T <= horizon)."""
    log_pi: float
    """ln pi(actions | states) under the sampling policy."""
    log_uniform: float
    """ln U(actions): the uniform action policy's density of the same actions."""


def _truncnorm(mean: np.ndarray, sigma: float, lo: np.ndarray, hi: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A draw of N(mean, sigma) truncated to [lo, hi] (inverse CDF) and its log-density."""
    a, b = special.ndtr((lo - mean) / sigma), special.ndtr((hi - mean) / sigma)
    u = a + (b - a) * rng.random(mean.shape)
    x = np.clip(mean + sigma * special.ndtri(np.clip(u, 1e-300, 1 - 1e-16)), lo, hi)
    z = (x - mean) / sigma
    logp = -0.5 * z * z - np.log(sigma * np.sqrt(2 * np.pi)) - np.log(np.maximum(b - a, 1e-300))
    return x, float(logp.sum())


def session_env_options(session: Session) -> dict[str, Any]:
    """The env options a session was taught with (as `soaprl.teaching.TeachConfig` recorded them)."""
    options = dict((session.config.get("config") or {}).get("env_options") or {})
    return {k: tuple(v) if isinstance(v, list) else v for k, v in options.items()}


def derived_sigma(task: Any, sessions: Sequence[Session]) -> float:
    """The RL's reuse exploration as an action std (module docstring)."""
    from soaprl.rl.search import PowerConfig

    setting = dict(task.search_defaults.get("power", {})).get("sigma", PowerConfig().sigma)
    # A task whose search sigma is set from its features ("auto") falls back to PoWER's default.
    sigma_theta = float(setting) if isinstance(setting, int | float) else PowerConfig().sigma
    feats = task.policy_features()
    norms = np.concatenate([np.linalg.norm(feats.batch(s.episodes[-1].states), axis=1) for s in sessions])
    return sigma_theta * float(np.sqrt(np.mean(norms * norms)))


def sample_rollouts(task: Any, session: Session, n: int, config: BoulariasConfig, sigma: float,
                    rng: np.random.Generator) -> list[Rollout]:
    """``n`` rollouts of the sampling policy on ``session``'s teaching env, at most H steps each."""
    from soaprl.policy import LinearPolicy

    env = task.make_env(**{**task.default_env_options, **session_env_options(session)})
    lo = np.asarray(env.action_space.low, dtype=np.float64)
    hi = np.asarray(env.action_space.high, dtype=np.float64)
    if session.policy_theta is None:
        raise SoaprlError("REIRL (Boularias) samples the taught policy: the session has none")
    policy = LinearPolicy(task.policy_features(), session.policy_theta, low=float(lo.min()),
                          high=float(hi.max()))
    log_u_step = -float(np.sum(np.log(hi - lo)))
    out = []
    for _ in range(n):
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        states, log_pi, steps = [], 0.0, 0
        for _ in range(config.horizon):
            obs = np.asarray(obs, dtype=np.float64)
            states.append(obs)
            if config.sampler == "uniform":
                action = lo + (hi - lo) * rng.random(lo.shape)
                log_pi += log_u_step
            else:
                action, logp = _truncnorm(np.clip(policy.predict(obs), lo, hi), sigma, lo, hi, rng)
                log_pi += logp
            steps += 1
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        out.append(Rollout(np.array(states), log_pi, log_u_step * steps))
    env.close()
    return out


#: Rollouts drawn from a config's own seed, by (sessions, sampling settings): `BoulariasLearner.sample`.
_SAMPLED: dict[tuple, tuple[list[Rollout], float]] = {}
_SAMPLED_MAX = 32


def _split(n: int, parts: int) -> list[int]:
    return [n // parts + (1 if i < n % parts else 0) for i in range(parts)]


def _log_normalise(x: np.ndarray) -> np.ndarray:
    return x - logsumexp(x)


class BoulariasLearner:
    """REIRL on rollouts of a known sampling policy, with importance weights (module docstring)."""

    name = "reirl-boularias"
    use_preferences = False

    def __init__(self, config: BoulariasConfig | None = None) -> None:
        self.config = config or BoulariasConfig()

    def counts(self, spec: RBFSpec, episodes: Sequence[Episode | Rollout]) -> np.ndarray:
        """(n, k + 1) normalised discounted counts of ``episodes`` under this config."""
        c = self.config
        return np.stack([discounted_counts(spec, ep.states, c.horizon, c.gamma) for ep in episodes])

    def heldout_score(self, reward: LinearReward, spec: RBFSpec, held: Session) -> float:
        """ln P(``held``'s expert) under the model: theta . f_E - ln sum_j Q_j exp(theta . f_j).

        The samples j are ``held``'s own (its sampler's rollouts, and for REIRLp its ranked
        COACH episodes), drawn as `build` draws them: the held-out log-likelihood of the
        maximum-entropy model, 0 for the zero reward.
        """
        problem, _ = self.build([held], spec)
        theta = np.append(reward.w, reward.w_abs or 0.0)
        return float(problem.f_hat @ theta - logsumexp(problem.log_q + problem.samples @ theta))

    def sample(self, sessions: Sequence[Session],
               rng: np.random.Generator | None = None) -> tuple[list[Rollout], float]:
        """The rollouts of the sampling policy, split evenly over ``sessions``, and its sigma.

        Without ``rng`` they are a function of the sessions and the sampling settings (the
        Generator seeded from ``seed``), so they are kept for the next call with the same ones:
        an eps sweep solves many duals over one set of rollouts.
        """
        from soaprl.task import get_task

        c = self.config
        key = None
        if rng is None:
            key = (tuple(s.content_hash for s in sessions), c.samples, c.horizon, c.sampler, c.sigma,
                   c.seed)
            if key in _SAMPLED:
                return _SAMPLED[key]
        task = get_task(sessions[0].config.get("task_file") or sessions[0].task)
        rng = np.random.default_rng(c.seed) if rng is None else rng
        sigma = float(c.sigma) if c.sigma is not None else derived_sigma(task, sessions)
        rollouts = [r for s, n in zip(sessions, _split(c.samples, len(sessions)), strict=True)
                    for r in sample_rollouts(task, s, n, c, sigma, rng)]
        if key is not None:
            if len(_SAMPLED) >= _SAMPLED_MAX:
                _SAMPLED.pop(next(iter(_SAMPLED)))
            _SAMPLED[key] = (rollouts, sigma)
        return rollouts, sigma

    def build(self, sessions: Sequence[Session], spec: RBFSpec,
              rng: np.random.Generator | None = None) -> tuple[ReirlProblem, dict[str, Any]]:
        """The dual and what was sampled (sigma, reference ESS) for ``sessions``."""
        rollouts, sigma = self.sample(sessions, rng)
        return self.problem(sessions, spec, rollouts, sigma)

    def problem(self, sessions: Sequence[Session], spec: RBFSpec, rollouts: Sequence[Rollout],
                sigma: float | None = None) -> tuple[ReirlProblem, dict[str, Any]]:
        """The dual of ``sessions`` (experts, and for REIRLp the ranked COACH episodes) over
        the given ``rollouts``, with their importance weights and eps; what was sampled."""
        c = self.config
        if not rollouts:
            raise SoaprlError("REIRL (Boularias) needs at least one sampled rollout")
        log_pi = np.array([r.log_pi for r in rollouts])
        log_u = np.array([r.log_uniform for r in rollouts])
        log_w_uniform = _log_normalise(log_u - log_pi)
        log_w = log_w_uniform if c.reference == "uniform" else _log_normalise(np.zeros(len(rollouts)))
        samples = self.counts(spec, rollouts)
        if self.use_preferences:
            coach = [ep for s in sessions for ep in s.episodes[:-1]]
            ranks = np.concatenate([preference_ranks([ep.preference for ep in s.episodes[:-1]])
                                    for s in sessions])
            # A rollout keeps its normalised weight (mean 1 over rollouts), a COACH episode
            # Rank / mean Rank: an average episode counts as much as an average rollout.
            log_w = np.concatenate([log_w + np.log(len(rollouts)), np.log(ranks / ranks.mean())])
            log_w = _log_normalise(log_w)
            samples = np.concatenate([samples, self.counts(spec, coach)])
        experts = self.counts(spec, [s.episodes[-1] for s in sessions])
        lo = np.full(spec.n_features, np.inf)
        hi = np.full(spec.n_features, -np.inf)
        for states in [ep.states for s in sessions for ep in s.episodes] + [r.states for r in rollouts]:
            phi = spec.batch(states[: c.horizon])
            lo, hi = np.minimum(lo, phi.min(axis=0)), np.maximum(hi, phi.max(axis=0))
        padded = bool(np.any(samples[:, -1] > 0) or np.any(experts[:, -1] > 0))
        width = np.append(hi - lo, 1.0 if padded else 0.0)
        eps = c.eps_scale * width * np.sqrt(-np.log(1.0 - c.delta) / (2.0 * len(sessions)))
        info = {
            "sigma": sigma, "sigma_rule": "given" if c.sigma is not None or sigma is None else
            "PoWER sigma x RMS |f(s)| over the experts' states",
            "rollouts": len(rollouts),
            "rollout_steps_mean": float(np.mean([len(r.states) for r in rollouts])),
            "rollouts_at_horizon": int(sum(len(r.states) >= c.horizon for r in rollouts)),
            "reference_ess_uniform": effective_sample_size(np.exp(log_w_uniform)),
            "reference_ess": effective_sample_size(np.exp(log_w)),
            "eps_mean": float(eps.mean()),
        }
        return ReirlProblem(samples, log_w, experts.mean(axis=0), eps), info

    def learn(self, sessions: Sequence[Session], spec: RBFSpec,
              rng: np.random.Generator | None = None) -> LinearReward:
        """Sample, weight, solve the dual; w = theta over phi, w_abs its absorbing entry, scale 1."""
        task = check_sessions(sessions, spec)
        if spec.action_size:
            # The rollouts' counts read states only; state-action features would need the
            # sampled actions recorded beside them (not built).
            raise SoaprlError("REIRL (Boularias) learns over state features; this reward spec also "
                              f"reads {spec.action_size} action entries")
        problem, info = self.build(sessions, spec, rng)
        theta, report = solve_dual(problem, self.config.solver())
        diagnostics = {
            **solve_diagnostics(problem, report),
            "construction": "boularias",
            **info,
            "eps": {"rule": "Hoeffding for normalised counts: scale x (b_i - a_i) x "
                            "sqrt(-ln(1 - delta) / (2 n))", "delta": self.config.delta,
                    "scale": self.config.eps_scale, "n_experts": len(sessions),
                    "mean": float(problem.eps.mean()), "max": float(problem.eps.max())},
        }
        horizon = resolve_horizon(sessions, spec, True)
        return LinearReward(
            spec=spec, w=theta[:-1].copy(), w_abs=float(theta[-1]), horizon=horizon, task=task,
            method=self.name, scale=1.0, sessions=[s.content_hash for s in sessions],
            config={
                "learner": self.config.to_dict(),
                "normalization": f"discounted counts (gamma = {self.config.gamma}, horizon "
                                 f"{self.config.horizon}) over sum_t gamma^t; per-step reward theta . phi",
                "experts": [f"{s.content_hash[:12]}:{s.episodes[-1].index}" for s in sessions],
                "n_samples": int(problem.samples.shape[0]),
                "reference": self.config.reference + (" + ranks of eqs. 6-7" if self.use_preferences else ""),
                "stop": {k: v for k, v in report.items() if k != "ess_trace"},
                "diagnostics": diagnostics,
            },
        )


class BoulariasPLearner(BoulariasLearner):
    """REIRLp on the Boularias construction: the same rollouts plus the ranked COACH episodes."""

    name = "reirlp-boularias"
    use_preferences = True

