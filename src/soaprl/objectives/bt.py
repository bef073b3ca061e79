"""Bradley-Terry preference learner: the logistic likelihood of modern RLHF (Christiano et al. 2017).

Over the session's comparisons (each consecutive pair (zeta_{j-1}, zeta_j) with p_j != 0, plus,
with ``green_light``, the approved final episode preferred to every earlier one),

    P(zeta_a preferred to zeta_b) = sigmoid(w . (f(zeta_a) - f(zeta_b))),

and w maximizes the log-likelihood minus an L2 prior (l2 / 2) |w|^2 (L-BFGS, the loss is
smooth and strictly convex). f are the length-normalized feature counts the perceptron and
REIRL use (`trajectory_features`, with the absorbing count
when the task has an absorbing end); the per-step reward is (w / T_ref) . phi(s). Unlike
SOAP's summed steps, a comparison's pull on w saturates once w ranks it right, so one
mistaken comparison costs at most a bounded likelihood term.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.absorbing import resolve_horizon, split_weights
from soaprl.objectives.learners import check_sessions, trajectory_features
from soaprl.objectives.reward import LinearReward
from soaprl.objectives.soap import approved, taught_settings
from soaprl.trajectory import Session


@dataclass(frozen=True)
class BradleyTerryConfig:
    """Settings of the Bradley-Terry learner."""

    l2: float = 0.1
    """Weight of the L2 prior (l2 / 2) |w|^2 on w over the normalized counts (> 0)."""
    green_light: bool | None = None
    """Add the green light's pairs (None: as the sessions were taught, else the task's
    ``soap_green_light``)."""
    absorbing: bool | None = None
    """Absorbing end of episode (None: as the sessions were taught, else the task's setting)."""
    max_iter: int = 1000
    """L-BFGS iteration cap."""

    def __post_init__(self) -> None:
        if not (np.isfinite(self.l2) and self.l2 > 0):
            raise SoaprlError(f"bt l2 must be > 0, got {self.l2}")
        if self.max_iter < 1:
            raise SoaprlError(f"bt max_iter must be >= 1, got {self.max_iter}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def comparison_pairs(session: Session, green_light: bool) -> list[tuple[int, int]]:
    """(preferred, other) episode positions of one session's comparisons."""
    pairs = []
    for j in range(1, len(session.episodes)):
        p = session.episodes[j].preference
        if p > 0:
            pairs.append((j, j - 1))
        elif p < 0:
            pairs.append((j - 1, j))
    if green_light and approved(session):
        last = len(session.episodes) - 1
        pairs.extend((last, k) for k in range(last))
    return pairs


def bt_loss(w: np.ndarray, diffs: np.ndarray, l2: float) -> tuple[float, np.ndarray]:
    """Negative log-likelihood plus prior, and its gradient; ``diffs`` rows are f(pref) - f(other)."""
    m = diffs @ w
    loss = float(np.logaddexp(0.0, -m).sum()) + 0.5 * l2 * float(w @ w)
    # d/dm log(1 + e^-m) = -sigmoid(-m), computed without overflow
    s = np.exp(-np.logaddexp(0.0, m))
    grad = -(diffs.T @ s) + l2 * w
    return loss, grad


class BradleyTerryLearner:
    """Maximum a-posteriori Bradley-Terry weights over the sessions' comparisons."""

    name = "bt"

    def __init__(self, config: BradleyTerryConfig | None = None) -> None:
        self.config = config or BradleyTerryConfig()

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """w at the optimum of the penalized likelihood."""
        task = check_sessions(sessions, spec)
        horizon = resolve_horizon(sessions, spec, self.config.absorbing)
        green = (taught_settings(sessions)[1] if self.config.green_light is None
                 else self.config.green_light)
        tf, diffs = self._comparisons(sessions, spec, horizon, green)
        res = self._fit(diffs)
        agree = int(np.count_nonzero(diffs @ res.x > 0))
        w, w_abs = split_weights(res.x, horizon)
        return LinearReward(
            spec=spec,
            w=w,
            w_abs=w_abs,
            horizon=horizon,
            task=task,
            method=self.name,
            scale=tf.scale,
            sessions=[s.content_hash for s in sessions],
            config={
                "learner": self.config.to_dict(),
                "green_light": green,
                "normalization": f"feature counts divided by T_ref = {tf.t_ref} steps "
                "(longest episode); scale = 1 / T_ref",
                "t_ref": tf.t_ref,
                "comparisons": len(diffs),
                "ranked_right": agree,
                "fit": {"reason": str(res.message), "iterations": int(res.nit),
                         "loss": float(res.fun)},
            },
        )

    def _comparisons(self, sessions: Sequence[Session], spec: RBFSpec, horizon: int | None,
                     green: bool) -> tuple[Any, np.ndarray]:
        """The sessions' normalized counts and the rows f(preferred) - f(other), one per pair."""
        tf = trajectory_features(sessions, spec, horizon)
        rows = [f[a] - f[b] for s, f in zip(sessions, tf.features, strict=True)
                for a, b in comparison_pairs(s, green)]
        k = tf.features[0].shape[1]
        # No comparison (every preference 0, no green light): the prior's optimum, w = 0.
        return tf, (np.stack(rows) if rows else np.zeros((0, k)))

    def _fit(self, diffs: np.ndarray) -> Any:
        """L-BFGS on the penalized likelihood of ``diffs``; a one-line error if it diverged."""
        from scipy.optimize import minimize  # scipy.optimize imports slowly: only when used

        res = minimize(bt_loss, np.zeros(diffs.shape[1]), args=(diffs, self.config.l2), jac=True,
                       method="L-BFGS-B", options={"maxiter": self.config.max_iter})
        if not np.all(np.isfinite(res.x)):
            raise SoaprlError("Bradley-Terry did not converge to finite weights")
        return res

    def bootstrap(self, sessions: Sequence[Session], spec: RBFSpec, reward: LinearReward,
                  members: int, rng: np.random.Generator) -> np.ndarray:
        """``members`` refits on the comparison pairs drawn with replacement, as rows of
        (w [, w_abs]) in ``reward``'s scale (what `learn` gave)."""
        _, diffs = self._comparisons(sessions, spec, reward.horizon,
                                     bool(reward.config.get("green_light")))
        if len(diffs) == 0:
            return np.tile(reward.stacked_w, (members, 1))
        picks = rng.integers(0, len(diffs), size=(members, len(diffs)))
        return np.stack([self._fit(diffs[idx]).x for idx in picks])
