"""SOAP's reward update (eq. 5), shared by the online teaching loop and the batch learner.

Online (Algorithm 3, line 6) and batch use the very same `soap_update` on the very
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
from soaprl.objectives.absorbing import episode_phi, resolve_horizon, split_weights
from soaprl.objectives.learners import check_sessions, session_label
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session

#: How one comparison moves the weights: ``paper`` is eq. 5 as published; ``bounded`` divides
#: the difference Phi_j - Phi_{j-1} by its L1 norm, so every comparison moves w by alpha in
#: L1 whatever the two episodes' lengths (one mistaken comparison between a full-length and
#: an early episode no longer outweighs all the others).
SOAP_UPDATES = ("paper", "bounded")


def check_update(update: str) -> str:
    """``update`` if it names a SOAP update, else a one-line SoaprlError."""
    if update not in SOAP_UPDATES:
        raise SoaprlError(f"unknown SOAP update {update!r}; choose from {', '.join(SOAP_UPDATES)}")
    return update


def soap_update(
    w: np.ndarray, phi_prev: np.ndarray, phi_cur: np.ndarray, p: int, alpha: float,
    update: str = "paper",
) -> np.ndarray:
    """w + alpha (Phi(zeta_j) - Phi(zeta_{j-1})) p_j (``paper``), or its L1-bounded step, as a new array."""
    if update == "paper":
        return w + alpha * (phi_cur - phi_prev) * p
    check_update(update)
    d = phi_cur - phi_prev
    norm = float(np.abs(d).sum())
    return w + alpha * (d / norm) * p if norm > 0 else w.copy()


def green_light_update(
    w: np.ndarray, phis_before: Sequence[np.ndarray], phi_final: np.ndarray, alpha: float,
    update: str = "paper",
) -> np.ndarray:
    """The green light's comparisons: the approved final episode preferred to every earlier one.

    Applied once, after the last episode's own comparison; with the ``paper`` step the pair
    (final, previous) cancels a mistaken last preference exactly.
    """
    for phi in phis_before:
        w = soap_update(w, phi, phi_final, 1, alpha, update)
    return w


def approved(session: Session) -> bool:
    """True when the teacher approved the last episode (a green light, not the episode budget).

    The teaching loop records ``approved_episode``; an older session counts its green light
    unless the session used its whole budget (where the loop set the flag itself).
    """
    last = session.episodes[-1]
    if "approved_episode" in session.config:
        return session.config["approved_episode"] == last.index
    budget = session.config.get("config", {}).get("max_episodes") if isinstance(
        session.config.get("config"), dict) else None
    return bool(last.green_light) and (budget is None or len(session.episodes) < int(budget))


def soap_increments(session: Session, spec: RBFSpec, *, horizon: int | None = None,
                    update: str = "paper", green_light: bool = False
                    ) -> list[tuple[int, np.ndarray]]:
    """Eq. 5's change of w at every episode after zeta_0, in order: (episode position, delta),
    then, with ``green_light`` and an approved final episode, one (last position, delta) per
    green-light comparison. A step never depends on w, so the weights after any prefix are
    w_start plus its deltas (`soap_weights`), and a bootstrap resamples them
    (`soaprl.objectives.ensemble`)."""
    phis = [episode_phi(spec, session.episodes[0].states, horizon, session.episodes[0].actions)]
    zero = np.zeros_like(phis[0])
    out = []
    for j, ep in enumerate(session.episodes[1:], start=1):
        phi_cur = episode_phi(spec, ep.states, horizon, ep.actions)
        out.append((j, soap_update(zero, phis[-1], phi_cur, ep.preference, session.soap_alpha,
                                   update)))
        phis.append(phi_cur)
    if green_light and approved(session):
        last = len(session.episodes) - 1
        out.extend((last, soap_update(zero, phi, phis[-1], 1, session.soap_alpha, update))
                   for phi in phis[:-1])
    return out


def soap_weights(session: Session, spec: RBFSpec, w_start: np.ndarray, *,
                 horizon: int | None = None, update: str = "paper",
                 green_light: bool = False) -> list[np.ndarray]:
    """Eq. 5 replayed over one session from ``w_start``: the weights after each episode.

    Mirrors the online loop: w is unchanged after zeta_0, then updated after every later
    episode with its preference (p = 0 leaves it unchanged); ``horizon`` appends the
    absorbing count to every Phi (`episode_phi`);
    ``green_light`` adds the approved final episode's comparisons to its weights. Adding a
    delta of `soap_increments` is bit for bit the online ``soap_update`` (0 + x is x).
    """
    w = np.array(w_start, dtype=np.float64)
    out = [w]
    for j, delta in soap_increments(session, spec, horizon=horizon, update=update,
                                    green_light=green_light):
        w = w + delta
        if j < len(out):
            out[j] = w  # the green light's comparisons: the approved episode's own weights
        else:
            out.append(w)
    return out


@dataclass(frozen=True)
class SoapConfig:
    """SOAP's settings; alpha and w_init come from each session.

    Each None means "as the session was taught" (what the online loop recorded), so the batch
    result reproduces the online weights by default.
    """

    update: str | None = None
    """``paper`` (eq. 5) or ``bounded`` (see `SOAP_UPDATES`)."""
    green_light: bool | None = None
    """Add the green light's comparisons (the approved final episode preferred to each earlier one)."""
    absorbing: bool | None = None
    """Absorbing end of episode (`soaprl.objectives.absorbing`)."""

    def __post_init__(self) -> None:
        if self.update is not None:
            check_update(self.update)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def taught_settings(sessions: Sequence[Session]) -> tuple[str, bool]:
    """(update, green_light) the sessions were taught with online (old sessions: the paper's)."""
    updates = {str(s.config.get("soap_update", "paper")) for s in sessions}
    greens = {bool(s.config.get("soap_green_light", False)) for s in sessions}
    return (updates.pop() if len(updates) == 1 else "paper",
            greens.pop() if len(greens) == 1 else False)


class SoapLearner:
    """Eq. 5 in batch over chained sessions (see the module docstring)."""

    name = "soap"

    def __init__(self, config: SoapConfig | None = None) -> None:
        self.config = config or SoapConfig()

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """The SOAP reward after the last episode of the last session."""
        task = check_sessions(sessions, spec)
        horizon = resolve_horizon(sessions, spec, self.config.absorbing)
        update, green = self._settings(sessions)
        size = spec.n_features + (horizon is not None)
        w = None
        report = []
        for i, s in enumerate(sessions):
            w_init = np.asarray(s.w_init, dtype=np.float64).reshape(-1)
            if w_init.size == 0:  # a session that did not record w_init started from zero
                w_init = np.zeros(size)
            if horizon is not None and w_init.shape[0] == spec.n_features:
                w_init = np.append(w_init, 0.0)  # a w_init without absorbing weight starts it at 0
            if horizon is None and w_init.shape[0] == size + 1:
                w_init = w_init[:-1]  # taught with an absorbing end, learned without one
            if w_init.shape[0] != size:
                raise SoaprlError(
                    f"{session_label(s, i)}: w_init has {w_init.shape[0]} weights, the reward "
                    f"features have {spec.n_features}"
                )
            if not np.isfinite(s.soap_alpha):
                raise SoaprlError(f"{session_label(s, i)}: soap_alpha must be finite")
            chained = w is None or bool(np.array_equal(w_init, w))
            trace = soap_weights(s, spec, w_init if w is None else w, horizon=horizon,
                                 update=update, green_light=green)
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
        w, w_abs = split_weights(w, horizon)
        return LinearReward(
            spec=spec,
            w=w,
            w_abs=w_abs,
            horizon=horizon,
            task=task,
            method=self.name,
            scale=1.0,
            sessions=[s.content_hash for s in sessions],
            config={"learner": self.config.to_dict(), "update": update, "green_light": green,
                    "sessions": report,
                    "normalization": "none (raw feature sums, as taught online)"},
        )

    def _settings(self, sessions: Sequence[Session]) -> tuple[str, bool]:
        """(update, green_light): this config's, else as the sessions were taught."""
        taught_update, taught_green = taught_settings(sessions)
        return (taught_update if self.config.update is None else self.config.update,
                taught_green if self.config.green_light is None else self.config.green_light)

    def bootstrap(self, sessions: Sequence[Session], spec: RBFSpec, reward: LinearReward,
                  members: int, rng: np.random.Generator) -> np.ndarray:
        """``members`` rewards from the sessions' comparisons drawn with replacement: the start
        plus resampled deltas of `soap_increments` (``reward``: what `learn` gave), as rows of
        (w [, w_abs])."""
        update, green = self._settings(sessions)
        deltas = np.array([d for s in sessions for _, d in soap_increments(
            s, spec, horizon=reward.horizon, update=update, green_light=green)])
        if len(deltas) == 0:
            return np.tile(reward.stacked_w, (members, 1))
        start = reward.stacked_w - deltas.sum(axis=0)
        counts = rng.multinomial(len(deltas), np.full(len(deltas), 1.0 / len(deltas)), size=members)
        return start + counts @ deltas
