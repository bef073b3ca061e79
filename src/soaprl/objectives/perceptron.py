"""The preference perceptron (Algorithm 1) applied to consecutive taught episodes.

Each compared pair (zeta_{j-1}, zeta_j) with p_j != 0 is one round: the perceptron
"presents" the episode its current w ranks higher, the preference names the better one, and
w moves by f(better) - f(presented), which is zero when it already ranked them right. Ties
count as mistakes (w_1 = 0 ranks everything equal and would otherwise never move). p_j = 0
gives no feedback and is skipped. Sessions are visited in order, continuing the same w;
``epochs`` > 1 repeats the pass (1 is Algorithm 1 as written). Features are the
length-normalized counts also used by REIRL (w over f, scale = 1 / T_ref).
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
from soaprl.trajectory import Session


@dataclass(frozen=True)
class PerceptronConfig:
    """Settings of the preference perceptron."""

    epochs: int = 1
    """Passes over the compared pairs (1 = Algorithm 1)."""
    absorbing: bool | None = None
    """Absorbing end of episode (None: as the sessions were taught, else the task's setting)."""

    def __post_init__(self) -> None:
        if self.epochs < 1:
            raise SoaprlError(f"perceptron epochs must be >= 1, got {self.epochs}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


class PerceptronLearner:
    """Algorithm 1 over the preference-labelled episode pairs of the sessions."""

    name = "perceptron"

    def __init__(self, config: PerceptronConfig | None = None) -> None:
        self.config = config or PerceptronConfig()

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """w after the last round."""
        task = check_sessions(sessions, spec)
        horizon = resolve_horizon(sessions, spec, self.config.absorbing)
        tf = trajectory_features(sessions, spec, horizon)
        w = np.zeros(tf.features[0].shape[1])
        rounds = mistakes = 0
        for _ in range(self.config.epochs):
            for s, f in zip(sessions, tf.features, strict=True):
                for j in range(1, len(s.episodes)):
                    p = s.episodes[j].preference
                    if p == 0:
                        continue
                    better, worse = (f[j], f[j - 1]) if p > 0 else (f[j - 1], f[j])
                    rounds += 1
                    if w @ better <= w @ worse:  # presented the worse one (or a tie)
                        w = w + (better - worse)
                        mistakes += 1
        w, w_abs = split_weights(w, horizon)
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
                "normalization": f"feature counts divided by T_ref = {tf.t_ref} steps "
                "(longest episode); scale = 1 / T_ref",
                "t_ref": tf.t_ref,
                "rounds": rounds,
                "updates": mistakes,
            },
        )
