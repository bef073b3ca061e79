"""Synthetic teaching sessions with a known linear reward, for the objective tests."""

from __future__ import annotations

import hashlib

import numpy as np

from soaprl.features import RBFSpec
from soaprl.objectives.soap import soap_update
from soaprl.trajectory import Episode, Session


def small_spec() -> RBFSpec:
    """A 5x5 normalized grid over a 2-D state: fast, and enough to show structure."""
    return RBFSpec.grid(
        dims=(0, 1), lows=(-1.0, -1.0), highs=(1.0, 1.0), counts=(5, 5), state_size=2,
        names=("a", "b"),
    )


def true_weights(spec: RBFSpec, goal: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
    """A known reward: high near ``goal``, low far from it."""
    return spec(np.asarray(goal)) * spec.n_features - 1.0


def make_session(
    rng: np.random.Generator,
    spec: RBFSpec,
    *,
    n_episodes: int = 12,
    task: str = "synthetic",
    w_init: np.ndarray | None = None,
    alpha: float = 0.5,
    preferences: str = "true",
    start: tuple[float, float] = (-0.8, -0.8),
    goal: tuple[float, float] = (0.5, 0.5),
) -> Session:
    """Episodes of random states drifting from ``start`` to ``goal``, getting longer.

    Preferences are the sign of the true return difference ("true"), all zero ("zero"),
    or the SOAP weights are recorded online with :func:`soap_update` as the teaching loop
    does, so that batch and online can be compared.
    """
    w_true = true_weights(spec, goal)
    w = np.zeros(spec.n_features) if w_init is None else np.array(w_init, dtype=np.float64)
    w0 = w.copy()
    episodes: list[Episode] = []
    weights: list[np.ndarray] = []
    digest = hashlib.sha256()
    prev_ret = None
    prev_phi = None
    for j in range(n_episodes):
        frac = j / max(n_episodes - 1, 1)
        centre = (1 - frac) * np.asarray(start) + frac * np.asarray(goal)
        length = int(20 + 15 * j + rng.integers(0, 10))
        states = centre + rng.normal(0.0, 0.35 * (1.2 - frac), size=(length, 2))
        phi = spec.summed(states)
        ret = float(w_true @ phi)
        p = 0
        if prev_ret is not None and preferences == "true":
            p = 1 if ret > prev_ret else -1
        if prev_phi is not None:
            w = soap_update(w, prev_phi, phi, p, alpha)
        ep = Episode(
            index=j,
            states=states,
            actions=np.zeros((length, 1)),
            corrections=np.zeros((length, 1), dtype=np.int8),
            baseline_return=float(length),
            terminated=j < n_episodes - 1,
            preference=p,
            green_light=j == n_episodes - 1,
        )
        episodes.append(ep)
        weights.append(w)
        digest.update(states.tobytes())
        prev_ret, prev_phi = ret, phi
    return Session(
        task=task,
        episodes=tuple(episodes),
        weights=tuple(weights),
        w_init=w0,
        soap_alpha=alpha,
        policy_theta=None,
        psi=None,
        config={"task": task},
        content_hash=digest.hexdigest(),
    )
