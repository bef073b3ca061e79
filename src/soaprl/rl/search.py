"""Episodic policy search over linear-policy weights: PoWER (default) and CEM, one seam.

Both explore in parameter space: every episode rolls out theta + eps with eps ~ N(0, diag
sigma^2) held fixed for the whole episode, so the compiled episode stays deterministic and the
searches need only (theta, return) pairs. The seam is ask/tell, one episode at a time:

    theta = search.ask(rng); search.tell(theta, episode_return); search.mean  # no exploration

**Return transform.** PoWER weights rollouts by their returns, which must be non-negative, and
a learned reward's returns can be negative or arbitrarily scaled. So the returns of the
rollouts kept in memory are mapped to weights u_i = exp(beta (R_i - R_max) / (R_max - R_min)),
which is positive, equals 1 for the best rollout and exp(-beta) for the worst kept one, and is
invariant to shifting and (positive) scaling of the reward; with all kept returns equal every
weight is 1. ``transform="shift"`` uses u_i = R_i - R_min (+ a tiny floor) instead.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import asdict, dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from soaprl.errors import SoaprlError


@runtime_checkable
class PolicySearch(Protocol):
    """An episodic search over a flat parameter vector, one rollout at a time."""

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """The parameters to roll out next (exploration included)."""

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False,
             members: np.ndarray | None = None) -> None:
        """Report a rollout of ``theta`` (from `ask`): its return, whether it failed, and its
        returns under the reward's ensemble members (None: the reward has none)."""

    @property
    def mean(self) -> np.ndarray:
        """The current policy without exploration."""


def tell(search: PolicySearch, theta: np.ndarray, ret: float, terminated: bool,
         members: np.ndarray | None) -> None:
    """``search.tell`` with the members' returns only when there are some, so searches written
    before reward ensembles (three arguments) keep working."""
    if members is None:
        search.tell(theta, ret, terminated)
    else:
        search.tell(theta, ret, terminated, members)


def return_weights(returns: np.ndarray, transform: str, beta: float) -> np.ndarray:
    """Non-negative weights for ``returns`` (see the module docstring)."""
    returns = np.asarray(returns, dtype=np.float64)
    hi, lo = float(returns.max()), float(returns.min())
    spread = hi - lo
    if spread <= 1e-12 * max(1.0, abs(hi)):
        return np.ones_like(returns)
    if transform == "exp":
        return np.exp(beta * (returns - hi) / spread)
    if transform == "shift":
        return (returns - lo) / spread + 1e-6
    raise SoaprlError(f"unknown return transform {transform!r}; choose exp or shift")


class _GaussianSearch:
    """Shared by PoWER and CEM: a mean and per-weight sigma, explored by theta + sigma * N(0, I)."""

    def __init__(self, theta0: np.ndarray, sigma: float) -> None:
        self._mean = np.array(theta0, dtype=np.float64).reshape(-1)
        self.sigma = np.full(self._mean.shape, sigma)

    @property
    def mean(self) -> np.ndarray:
        """The current policy without exploration."""
        return self._mean

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """theta + sigma * N(0, I)."""
        return self._mean + self.sigma * rng.standard_normal(self._mean.shape[0])


#: The 1/5 success rule's steps in log sigma (`PowerConfig.success_rule`): up on a rollout that
#: entered the memory, down on one that did not; 1/5 * UP = 4/5 * DOWN.
SUCCESS_UP, SUCCESS_DOWN = 1.0 / 3.0, 1.0 / 12.0


#: PowerConfig's rules a task file's ``[search]`` may set (and `TrainConfig` records only when
#: they differ from PoWER's default or the task's, so older configs keep their hashes).
POWER_KEYS = ("floor_at_start", "success_rule", "consensus")


@dataclass(frozen=True)
class PowerConfig:
    """PoWER with importance sampling over the best rollouts kept in memory."""

    sigma: float = 3.0
    """Initial exploration standard deviation of every weight (actions saturate at +-1, so
    large weights are fine; 0.5 stalled in a drifting-cart basin, see docs/rl.md)."""
    sigma_min: float = 0.3
    """Floor of the exploration standard deviation."""
    sigma_decay: float = 0.999
    """Multiplies sigma after every episode (before adaptation)."""
    adapt: bool = False
    """Also shrink sigma to the return-weighted spread of the best rollouts around the mean
    (off: it collapsed exploration within tens of episodes on the cart-pole)."""
    n_best: int = 10
    """Rollouts the update averages over (the importance-sampling memory)."""
    transform: str = "exp"
    """Return transform to non-negative weights: ``exp`` or ``shift``."""
    beta: float = 3.0
    """Sharpness of the ``exp`` transform."""
    cap_ties: bool = True
    """Ties judged on the step cap, for every reward alike (issue 18; engine 4): once the run
    has seen a failed (terminated) rollout and every kept rollout ran to the cap, a rollout
    that also ran to the cap replaces the oldest kept one, whatever its return. The baseline's
    capped returns tie exactly, so this is what the plain rule already does for it (its numbers
    are unchanged); a learned reward gives capped rollouts different returns and, under the
    plain rule (False), its mean freezes among them (docs/claims.md). Tasks whose episodes
    never fail (fixed duration) are unchanged."""
    floor_at_start: bool = False
    """Admit to the memory only rollouts whose return is at least the first rollout's (the first
    told after a (re)start). A reuse run rolls the taught policy out first (the reuse protocol),
    so the memory then holds the taught policy and only rollouts that did at least as well under
    the optimized reward, and the mean, their weighted average, stays among policies no worse
    than the taught one instead of averaging in the worse explorations while the memory fills
    (an elitist rule, a trust region in return; docs/rl.md, "Reusing a taught policy"). Off by
    default: a task file turns it on in ``[search]``, ``soaprl train --floor-at-start`` too."""
    consensus: float = 0.0
    """With a reward that carries an ensemble (`soaprl.objectives.ensemble`): admit a rollout
    only when at least this share of the members give it a return at least their return of
    the first rollout (a reuse run's taught policy), checked before the memory rule; 0: off
    (the default). A learned reward's error is where its members disagree, so RL moves only
    where the preferences it was learned from agree it is no worse (docs/rl.md). A task
    file's ``[search] consensus``, ``soaprl train --consensus``."""
    success_rule: bool = False
    """Rechenberg's 1/5 success rule on sigma: after every rollout but the first, sigma times
    exp(1/3) if the rollout entered the memory, else times exp(-1/12) (so sigma holds still
    when one in five gets in), never above the initial sigma. From a taught policy that does
    the task almost every exploration is worse, so exploration shrinks to the size at which
    the reward's ranking can be trusted near it (on the reacher a wide exploration the learned
    reward ranked above the taught policy cost 13% of the env return; docs/rl.md); where the
    taught policy fails, explorations get in and sigma stays. Off by default (a task file's
    ``[search]``, ``soaprl train --success-rule``)."""

    def __post_init__(self) -> None:
        if not (self.sigma > 0 and self.sigma_min > 0 and 0 < self.sigma_decay <= 1):
            raise SoaprlError("PoWER: sigma, sigma_min > 0 and 0 < sigma_decay <= 1 required")
        if self.n_best < 1 or self.beta <= 0 or self.transform not in ("exp", "shift"):
            raise SoaprlError("PoWER: n_best >= 1, beta > 0, transform exp|shift required")
        if isinstance(self.consensus, bool) or not 0 <= self.consensus <= 1:
            raise SoaprlError(f"PoWER: consensus must be a share in [0, 1], got {self.consensus!r}")


class Power(_GaussianSearch):
    """PoWER (Kober & Peters): theta <- sum_i u_i theta_i / sum_i u_i over the best rollouts.

    With parameter-space exploration held for the episode this is the importance-sampled
    PoWER update theta + <u (theta_i - theta)> / <u>, the average taken over the ``n_best``
    rollouts kept in memory (old rollouts stay as long as they rank).

    **Memory rule** (exact; a compiled mirror must follow it). Every told rollout gets an
    arrival index (0, 1, 2, ... over all tells, kept or not). While fewer than ``n_best`` are
    kept, the rollout is added. Otherwise let W be the lowest return kept:

    - ``ret > W`` or ``ret == W`` (exact float equality): the rollout replaces the kept entry
      with return W, and among several entries with return W the one with the smallest
      arrival index (the oldest);
    - ``ret < W``: the rollout is discarded;
    - except with ``cap_ties`` (`PowerConfig`): once any told rollout was terminated,
      a rollout that was not (it ran to the cap) replaces the kept entry with the smallest
      arrival index when every kept entry also ran to the cap, whatever the returns;
    - and with ``floor_at_start``, before all of the above: a rollout (other than the first,
      arrival index 0) whose return is below the first rollout's is discarded;
    - and with ``consensus`` and members told, next: a rollout for which fewer than that share
      of the members' returns are at least their returns of the first rollout is discarded.

    Then u = `return_weights` of the kept returns, normalized to sum 1, and the mean is
    sum_i u_i theta_i over the kept entries (in any order: it is a sum). Sigma: times
    ``sigma_decay``; with ``adapt`` (once the memory is full) at most the u-weighted spread of
    the kept thetas around the old mean; with ``success_rule`` (not on the first rollout) times
    exp(`SUCCESS_UP`) if this rollout entered the memory, else times exp(-`SUCCESS_DOWN`), and
    at most the initial sigma; then at least ``sigma_min``. Admitting ties is
    what keeps a capped return working: under +1 per step capped at 5000, once ``n_best``
    rollouts reach the cap a strictly-better rule admits nothing more and the mean freezes
    (issue 11); with ties admitted the mean becomes the average of the latest capped
    rollouts and keeps moving.
    """

    def __init__(self, theta0: np.ndarray, config: PowerConfig | None = None) -> None:
        self.config = config or PowerConfig()
        super().__init__(theta0, self.config.sigma)
        # Min-heap on (return, arrival index): the root is the worst rollout kept and, among
        # tied worst ones, the oldest, which is exactly the entry the memory rule replaces.
        # The index also keeps the heap from ever comparing arrays.
        self._memory: list[tuple[float, int, np.ndarray]] = []
        self._count = 0
        # cap_ties: arrival index -> ran to the cap (not terminated); a failure seen yet.
        self._capped: dict[int, bool] = {}
        self._failed = False
        self._floor = -math.inf  # floor_at_start: the first rollout's return
        self._member_floor: np.ndarray | None = None  # consensus: its members' returns

    @property
    def floor(self) -> float:
        """The return a rollout needs to enter the memory (-inf without ``floor_at_start``)."""
        return self._floor

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False,
             members: np.ndarray | None = None) -> None:
        """Keep the rollout if it ranks among the best, then re-average and adapt sigma."""
        cfg = self.config
        item = (float(ret), self._count, np.asarray(theta, dtype=np.float64))
        self._count += 1
        if cfg.cap_ties:
            self._capped[item[1]] = not terminated
            self._failed = self._failed or bool(terminated)
        if cfg.floor_at_start and item[1] == 0:
            self._floor = item[0]
        if cfg.consensus > 0 and members is not None and item[1] == 0:
            self._member_floor = np.asarray(members, dtype=np.float64).copy()
        admitted = True
        if item[0] < self._floor:
            admitted = False  # floor_at_start: worse than the first rollout (the taught policy's)
        elif (cfg.consensus > 0 and members is not None and self._member_floor is not None
              and float(np.mean(np.asarray(members) >= self._member_floor)) < cfg.consensus):
            admitted = False  # consensus: too few members rank it at least as high as the first
        elif len(self._memory) < cfg.n_best:
            heapq.heappush(self._memory, item)
        elif cfg.cap_ties and self._failed and not terminated and all(
                self._capped[m[1]] for m in self._memory):
            # Every kept rollout and this one ran to the cap: a tie on the task's own terms;
            # the oldest goes, as among the baseline's equal capped returns.
            oldest = min(range(len(self._memory)), key=lambda i: self._memory[i][1])
            self._memory[oldest] = item
            heapq.heapify(self._memory)
        elif item[0] >= self._memory[0][0]:
            # >=, not >: a tie with the worst kept must get in, or capped returns freeze
            # the mean (see the class docstring).
            heapq.heapreplace(self._memory, item)
        else:
            admitted = False
        if cfg.cap_ties:
            self._capped = {m[1]: self._capped[m[1]] for m in self._memory}
        returns = np.array([m[0] for m in self._memory])
        thetas = np.stack([m[2] for m in self._memory])
        u = return_weights(returns, cfg.transform, cfg.beta)
        u = u / u.sum()
        old = self._mean
        self._mean = u @ thetas
        sigma = self.sigma * cfg.sigma_decay
        if cfg.adapt and len(self._memory) >= cfg.n_best:
            spread = np.sqrt(u @ (thetas - old) ** 2)
            sigma = np.minimum(sigma, spread)
        if cfg.success_rule and item[1] > 0:
            sigma = np.minimum(sigma * math.exp(SUCCESS_UP if admitted else -SUCCESS_DOWN),
                               cfg.sigma)
        self.sigma = np.maximum(sigma, cfg.sigma_min)

    def state(self) -> dict[str, Any]:
        """Diagnostics: mean sigma and the best return kept."""
        best = max((m[0] for m in self._memory), default=math.nan)
        return {"sigma": float(self.sigma.mean()), "best_return": best}


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy method with a diagonal Gaussian."""

    sigma: float = 3.0
    """Initial standard deviation of every weight."""
    sigma_min: float = 0.5
    """Added to the refitted standard deviation, so exploration never collapses."""
    population: int = 10
    """Rollouts per generation."""
    elite_frac: float = 0.3
    """Fraction of a generation the refit uses."""
    smoothing: float = 1.0
    """New mean/std = smoothing * refit + (1 - smoothing) * old."""

    def __post_init__(self) -> None:
        if self.sigma <= 0 or self.sigma_min < 0 or self.population < 2:
            raise SoaprlError("CEM: sigma > 0, sigma_min >= 0 and population >= 2 required")
        if not 0 < self.elite_frac <= 1 or not 0 < self.smoothing <= 1:
            raise SoaprlError("CEM: elite_frac and smoothing must be in (0, 1]")


class CEM(_GaussianSearch):
    """The cross-entropy method: refit a diagonal Gaussian to each generation's elite.

    **Update rule** (exact; a compiled mirror must follow it). Rollouts are collected in
    arrival order until ``population`` are in. The elite are the first
    n_elite = max(1, round(elite_frac * population)) (Python's ``round``: halves go to the
    even integer) of a *stable* sort by descending return, so among tied returns the earlier
    sampled come first. Then mean <- k * elite.mean + (1 - k) * mean and
    sigma <- k * (elite.std(ddof=0) + sigma_min) + (1 - k) * sigma, k = ``smoothing``, and the
    generation is cleared.

    Ties are no trap here, unlike PoWER's memory: every generation is fresh, so when all
    rollouts reach a capped return the elite are simply the first n_elite fresh samples
    (independent draws, hence no bias) and the mean keeps moving.
    """

    def __init__(self, theta0: np.ndarray, config: CEMConfig | None = None) -> None:
        self.config = config or CEMConfig()
        super().__init__(theta0, self.config.sigma)
        self._batch: list[tuple[float, np.ndarray]] = []

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False,
             members: np.ndarray | None = None) -> None:
        """Collect the rollout; at the end of a generation refit to its elite."""
        cfg = self.config
        self._batch.append((float(ret), np.asarray(theta, dtype=np.float64)))
        if len(self._batch) < cfg.population:
            return
        # Stable sort on return only: ties keep sampling order, so results never depend on
        # comparing arrays.
        order = sorted(range(len(self._batch)), key=lambda i: -self._batch[i][0])
        n_elite = max(1, int(round(cfg.elite_frac * cfg.population)))
        elite = np.stack([self._batch[i][1] for i in order[:n_elite]])
        k = cfg.smoothing
        self._mean = k * elite.mean(axis=0) + (1 - k) * self._mean
        self.sigma = k * (elite.std(axis=0) + cfg.sigma_min) + (1 - k) * self.sigma
        self._batch = []

    def state(self) -> dict[str, Any]:
        """Diagnostics: mean sigma."""
        return {"sigma": float(self.sigma.mean())}


@dataclass(frozen=True)
class RestartConfig:
    """When a search that keeps failing has stalled, start it afresh (as IPOP-CMA-ES does)."""

    patience: int = 100
    """Episodes over which progress is judged; 0 disables restarts."""
    tol: float = 0.1
    """Stalled: the best return rose by less than tol * (best - worst) over ``patience``."""

    def __post_init__(self) -> None:
        if self.patience < 0 or self.tol < 0:
            raise SoaprlError("restarts: patience and tol must be >= 0")


class Restarting:
    """Wraps a search; restarts it from its initial state when it stalls on failures.

    The test is scale- and shift-free, so it works the same for learned rewards: since the
    last (re)start, the best return B_t has risen by less than ``tol`` times the spread
    B_t - W_t (W_t the worst return seen) over the last ``patience`` episodes, and the best
    rollout still ended by failure (``terminated``). A search that balances to the step cap
    has non-terminated best rollouts and is never restarted.
    """

    def __init__(self, make: Any, config: RestartConfig | None = None) -> None:
        self._make = make
        self.config = config or RestartConfig()
        self.restarts = 0
        self._start()

    def _start(self) -> None:
        self.search = self._make()
        self._best = -math.inf
        self._worst = math.inf
        self._best_failed = True
        self._history: list[float] = []

    @property
    def mean(self) -> np.ndarray:
        """The current policy without exploration."""
        return self.search.mean

    def ask(self, rng: np.random.Generator) -> np.ndarray:
        """Delegates to the wrapped search."""
        return self.search.ask(rng)

    def tell(self, theta: np.ndarray, ret: float, terminated: bool = False,
             members: np.ndarray | None = None) -> None:
        """Delegate, then restart if the search has stalled on failing rollouts."""
        tell(self.search, theta, ret, terminated, members)
        if ret > self._best:
            self._best = float(ret)
            self._best_failed = bool(terminated)
        self._worst = min(self._worst, float(ret))
        self._history.append(self._best)
        cfg = self.config
        if cfg.patience <= 0 or len(self._history) <= cfg.patience or not self._best_failed:
            return
        gain = self._best - self._history[-1 - cfg.patience]
        if gain <= cfg.tol * (self._best - self._worst):
            self.restarts += 1
            self._start()

    def state(self) -> dict[str, Any]:
        """The wrapped search's diagnostics and the number of restarts."""
        return {**self.search.state(), "restarts": self.restarts}


METHODS = ("power", "cem")


def make_search(
    method: str,
    theta0: np.ndarray,
    options: dict[str, Any] | None = None,
    restarts: RestartConfig | None = None,
) -> Restarting:
    """The search called ``method`` from ``theta0`` (config from ``options``), with restarts."""
    options = dict(options or {})
    theta0 = np.array(theta0, dtype=np.float64).reshape(-1)
    try:
        if method == "power":
            config: Any = PowerConfig(**options)
            cls: Any = Power
        elif method == "cem":
            config, cls = CEMConfig(**options), CEM
        else:
            raise SoaprlError(
                f"unknown search method {method!r}; choose from {', '.join(METHODS)}"
            )
    except TypeError as exc:
        raise SoaprlError(f"bad {method} options: {exc}") from None
    return Restarting(lambda: cls(theta0, config), restarts)


def default_options(method: str) -> dict[str, Any]:
    """The default config of ``method`` as a dict."""
    if method == "power":
        return asdict(PowerConfig())
    if method == "cem":
        return asdict(CEMConfig())
    raise SoaprlError(f"unknown search method {method!r}; choose from {', '.join(METHODS)}")
