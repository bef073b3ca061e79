"""COACH (Celemin & Ruiz-del-Solar): policy learning from binary corrections (Algorithm 2).

Per action dimension i with a correction h_i != 0, on the credited feature vector f:
  H_i = psi_i . f;  psi_i += beta (h_i - H_i) f / n       (human-feedback model)
  alpha_i = min(|psi_i . f| + alpha_floor, 1)             (adaptive rate, after the update)
  theta_i += alpha_i * h_i * e * f / n                    (policy)
with n = 1 under the ``plain`` step rule (the authors' and the paper's) and n = f . f under the
``normalized`` rule (as in normalized LMS). Under ``plain`` a correction moves the action by
alpha e (f . f), and with normalized Gaussians f . f falls geometrically with the grid's
dimensions (about 0.03 on the cart-pole's 4-D grid, 0.002 on a 6-D grid of 3 centres), so
teaching stalls on a larger state; under ``normalized`` it moves the action by alpha e (and the
human model by beta (h - H)) whatever the features: e is then in the action's units.
Credit assignment: people react late, so f is a weighted average of the feature vectors
of the steps ``credit_delays`` back, not the current one.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, replace

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.policy import LinearPolicy

#: Reaction delays of people correcting a robot, seconds (credit-assignment window).
CREDIT_WINDOW_S = (0.1, 0.3)
#: Steps a correction may arrive after the frame it was given on (a browser's network lag)
#: and still be credited to what the person saw (`Coach.step`'s ``lag``).
MAX_LAG_STEPS = 250
#: COACH's step rules (see the module docstring).
STEP_RULES = ("plain", "normalized")
#: A task file's COACH settings when it does not say (docs/tasks.md, ``[coach]``): the
#: normalized step, whose e is in action units, chosen on the cart-pole and the >= 6-D examples
#: (benchmarks/coach_step_rule.py, examples/README.md).
TASK_FILE_COACH = {"step_rule": "normalized", "error_magnitude": 0.2, "beta": 0.4}
#: Corrections whose median action move (in the policy's [-1, 1] units) falls below this over
#: `STALL_WINDOW` corrections get a warning: the teacher corrects and the action does not follow.
#: Measured (noisy teacher, 30 episodes): 0.004 on the cart-pole under the plain step (which
#: teaches it), 0.0013 on a 729-feature 6-D grid under the plain step (which never taught the
#: double pendulum), 0.1 under the normalized step.
STALL_MOVE = 0.002
STALL_WINDOW = 200


@dataclass(frozen=True)
class CoachConfig:
    """COACH settings; defaults follow the authors' cart-pole code."""

    error_magnitude: float = 5.0
    """e, the assumed constant error magnitude of a correction. The authors' code uses 1 with
    features of larger overlap; with the 256 normalized RBFs here f . f is about 0.03, and
    e = 5 gives the noisy teacher's 12-16 episodes to balance (e = 1 rarely balances)."""
    beta: float = 0.4
    """Learning rate of the human-feedback model H = psi . f."""
    alpha_floor: float = 0.05
    """Added to |H| so the policy still learns while H is still near zero."""
    credit_delays: tuple[int, ...] = ()
    """Delays (steps back) whose features share the credit of a correction; (0,) = off;
    empty = automatic (see `resolved`): 0.1-0.3 s back for a teacher who reacts late
    (a person, ``human-like``), off for a simulated teacher without delay."""
    credit_weights: tuple[float, ...] = ()
    """Weights of ``credit_delays`` (normalized to sum 1); empty = uniform."""
    step_rule: str = "plain"
    """``plain``: theta += alpha h e f (the paper's; a correction moves the action by
    alpha e (f . f), which shrinks as the grid grows); ``normalized``: theta += alpha h e f / (f . f)
    (the action moves by alpha e, e in action units, on any features)."""

    def __post_init__(self) -> None:
        if self.step_rule not in STEP_RULES:
            raise SoaprlError(f"COACH step_rule must be one of {', '.join(STEP_RULES)}, got "
                              f"{self.step_rule!r}")
        for name in ("error_magnitude", "beta", "alpha_floor"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
                raise SoaprlError(f"COACH {name} must be a finite number, got {value!r}")
        if self.credit_delays and min(self.credit_delays) < 0:
            raise SoaprlError("credit_delays must be delays >= 0")
        if self.credit_weights and len(self.credit_weights) != len(self.credit_delays):
            raise SoaprlError("credit_weights must match credit_delays")
        if self.credit_weights and (min(self.credit_weights) < 0 or sum(self.credit_weights) <= 0):
            raise SoaprlError("credit_weights must be >= 0 with a positive sum")
        if self.beta <= 0 or self.error_magnitude <= 0 or self.alpha_floor < 0:
            raise SoaprlError("COACH needs beta > 0, error_magnitude > 0, alpha_floor >= 0")

    def resolved(self, dt: float, teacher_reacts_late: bool) -> CoachConfig:
        """Fill automatic credit delays for a task stepping every ``dt`` seconds."""
        if self.credit_delays:
            return self
        if not teacher_reacts_late:
            return replace(self, credit_delays=(0,), credit_weights=())
        lo, hi = round(CREDIT_WINDOW_S[0] / dt), round(CREDIT_WINDOW_S[1] / dt)
        return replace(self, credit_delays=tuple(range(lo, hi + 1)), credit_weights=())

    @classmethod
    def without_credit_assignment(cls, **kwargs: object) -> CoachConfig:
        """Credit only the current step's features."""
        return cls(credit_delays=(0,), **kwargs)

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> CoachConfig:
        """Inverse of `to_dict` (a session from before step rules has the ``plain`` one)."""
        return cls(
            **{
                **data,
                "credit_delays": tuple(data.get("credit_delays", (0,))),
                "credit_weights": tuple(data.get("credit_weights", ())),
            }
        )

    @classmethod
    def for_task(cls, defaults: dict | None = None, **overrides: object) -> CoachConfig:
        """A task's COACH settings (``defaults``, e.g. `Task.coach`), then ``overrides`` (None
        values skipped: not given)."""
        given = {k: v for k, v in overrides.items() if v is not None}
        unknown = sorted(set(given) - set(cls.__dataclass_fields__))
        if unknown:
            raise SoaprlError(f"unknown COACH setting {unknown[0]!r}")
        return cls(**{**dict(defaults or {}), **given})  # type: ignore[arg-type]


class Coach:
    """Online COACH learner updating ``policy.theta`` in place."""

    def __init__(
        self, policy: LinearPolicy, config: CoachConfig, psi: np.ndarray | None = None
    ) -> None:
        self.policy = policy
        self.config = config
        self.psi = np.zeros_like(policy.theta) if psi is None else np.array(psi, dtype=float)
        if self.psi.shape != policy.theta.shape:
            raise SoaprlError(
                f"human model shape {self.psi.shape} does not match policy {policy.theta.shape}"
            )
        if not config.credit_delays:
            raise SoaprlError("resolve automatic credit delays first (CoachConfig.resolved)")
        delays = np.asarray(config.credit_delays)
        weights = np.asarray(config.credit_weights or np.ones(len(delays)), dtype=float)
        self._delays = delays
        self._weights = weights / weights.sum()
        self._history: deque[np.ndarray] = deque(maxlen=int(delays.max()) + 1 + MAX_LAG_STEPS)
        self._normalized = config.step_rule == "normalized"
        # How far recent corrections moved the action (for `stall_warning`).
        self._moves: deque[float] = deque(maxlen=STALL_WINDOW)
        self._n_corrections = 0
        self.stalled = False

    def start_episode(self) -> None:
        """Forget the previous episode's features (credit never crosses episodes)."""
        self._history.clear()

    def credited_features(self, lag: int = 0) -> np.ndarray:
        """Weighted average of the remembered features at the credit delays (counted back from
        ``lag`` steps ago: the step whose frame the person was looking at)."""
        n = len(self._history) - min(max(int(lag), 0), len(self._history) - 1)
        total, wsum = None, 0.0
        for d, w in zip(self._delays, self._weights, strict=True):
            if d < n:
                f = self._history[n - 1 - d]
                total = w * f if total is None else total + w * f
                wsum += w
        if total is None:
            # Fewer steps so far than the shortest delay (a correction at an episode's very
            # start): the earliest remembered step is the closest to what was reacted to.
            return self._history[0]
        return total / wsum

    def step(self, features: np.ndarray, h: np.ndarray, lag: int = 0) -> bool:
        """Remember this step's features and apply correction ``h``; True if it changed theta.

        ``lag``: the correction concerns the frame shown ``lag`` steps ago (it travelled over a
        network), so its credit is counted back from that step instead of this one.
        """
        self._history.append(features)
        h = np.asarray(h)
        if not np.any(h):
            return False
        f = self.credited_features(lag)
        cfg = self.config
        ff = float(f @ f)
        if self._normalized:
            if ff <= 0.0:  # no feature is active here: nothing to credit
                return False
            g = f / ff
        else:
            g = f
        for i in np.flatnonzero(h):
            hi = float(h[i])
            predicted = self.psi[i] @ f
            self.psi[i] += cfg.beta * (hi - predicted) * g
            alpha = min(abs(self.psi[i] @ f) + cfg.alpha_floor, 1.0)
            self.policy.theta[i] += alpha * hi * cfg.error_magnitude * g
            # The action at the credited features moved by this much (before clipping).
            self._moves.append(alpha * cfg.error_magnitude * float(g @ f))
        self._n_corrections += 1
        if (not self.stalled and len(self._moves) == STALL_WINDOW
                and self._n_corrections % 50 == 0 and float(np.median(self._moves)) < STALL_MOVE):
            self.stalled = True
        return True

    def stall_warning(self) -> str | None:
        """One ``warning:`` line when corrections stopped moving the action, else None."""
        if not self.stalled:
            return None
        return (f"warning: COACH's corrections moved the action by less than {STALL_MOVE} "
                f"(of the [-1, 1] range; median of {STALL_WINDOW} corrections): the teacher "
                f"corrects and the action does not follow (step rule {self.config.step_rule!r}, "
                f"error_magnitude {self.config.error_magnitude:g}); use "
                "--step-rule normalized (a task file's coach table: step_rule) or a larger "
                "error_magnitude (docs/tasks.md)")
