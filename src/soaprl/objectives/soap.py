"""SOAP's reward update (eq. 5), shared by the online teaching loop and the batch learner.

Online (Algorithm 3, line 6) and batch use the very same :func:`soap_update` on the very
same feature sums ``spec.summed(episode.states)``, so the batch result equals the weights
the session recorded bit for bit, not merely to round-off.

Several sessions are one chain: the weights start at the first session's ``w_init`` and
every session's updates are applied in order to the running weights. For the paper's two
runs this is exactly what was taught (the second run's ``w_init`` is the first run's
result). Sessions taught independently (each from its own ``w_init``) still chain: their
updates are added to the running weights, i.e. eq. 4 summed over all compared pairs with
the prior centred on the first session's ``w_init``; the reward's config records, per
session, whether its ``w_init`` matched the chain and whether the recomputed weights match
the ones it recorded online.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.learners import check_sessions, session_label
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session


def soap_update(
    w: np.ndarray, phi_prev: np.ndarray, phi_cur: np.ndarray, p: int, alpha: float
) -> np.ndarray:
    """w + alpha (Phi(zeta_j) - Phi(zeta_{j-1})) p_j, as a new array."""
    return w + alpha * (phi_cur - phi_prev) * p


def soap_weights(session: Session, spec: RBFSpec, w_start: np.ndarray) -> list[np.ndarray]:
    """Eq. 5 replayed over one session from ``w_start``: the weights after each episode.

    Mirrors the online loop: w is unchanged after zeta_0, then updated after every later
    episode with its preference (p = 0 leaves it unchanged).
    """
    w = np.array(w_start, dtype=np.float64)
    out = [w]
    phi_prev = spec.summed(session.episodes[0].states)
    for ep in session.episodes[1:]:
        phi_cur = spec.summed(ep.states)
        w = soap_update(w, phi_prev, phi_cur, ep.preference, session.soap_alpha)
        out.append(w)
        phi_prev = phi_cur
    return out


@dataclass(frozen=True)
class SoapConfig:
    """SOAP has no settings of its own: alpha and w_init come from each session."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


class SoapLearner:
    """Eq. 5 in batch over chained sessions (see the module docstring)."""

    name = "soap"

    def __init__(self, config: SoapConfig | None = None) -> None:
        self.config = config or SoapConfig()

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """The SOAP reward after the last episode of the last session."""
        task = check_sessions(sessions, spec)
        w = None
        report = []
        for i, s in enumerate(sessions):
            w_init = np.asarray(s.w_init, dtype=np.float64).reshape(-1)
            if w_init.size == 0:  # a session that did not record w_init started from zero
                w_init = np.zeros(spec.n_features)
            if w_init.shape[0] != spec.n_features:
                raise SoaprlError(
                    f"{session_label(s, i)}: w_init has {w_init.shape[0]} weights, the reward "
                    f"features have {spec.n_features}"
                )
            if not np.isfinite(s.soap_alpha):
                raise SoaprlError(f"{session_label(s, i)}: soap_alpha must be finite")
            chained = w is None or bool(np.array_equal(w_init, w))
            trace = soap_weights(s, spec, w_init if w is None else w)
            w = trace[-1]
            online = s.weights[-1] if len(s.weights) == len(s.episodes) else None
            report.append(
                {
                    "session": s.content_hash,
                    "alpha": s.soap_alpha,
                    "episodes": len(s.episodes),
                    "chained": chained,
                    "matches_online": None
                    if online is None
                    else bool(np.array_equal(np.asarray(online), w)),
                }
            )
        assert w is not None  # check_sessions refused an empty list
        return LinearReward(
            spec=spec,
            w=w,
            task=task,
            method=self.name,
            scale=1.0,
            sessions=[s.content_hash for s in sessions],
            config={"learner": self.config.to_dict(), "sessions": report,
                    "normalization": "none (raw feature sums, as taught online)"},
        )
