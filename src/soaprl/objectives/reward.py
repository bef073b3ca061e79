"""`LinearReward`: r(s) = w . phi(s) over an RBF feature spec, with provenance, as JSON.

**Absorbing end of episode** (Kostrikov et al. 2019, "Discriminator-Actor-Critic"): a reward
may carry an absorbing weight ``w_abs`` and a horizon H. An episode that ended after t_end < H
steps then spends its remaining H - t_end steps in an absorbing state with its own feature,
paid w_abs each; its return is sum_t w . phi(s_t) + (H - t_end) w_abs. Over normalized features
(each phi(s) sums to 1) this equals sum_t (w - w_abs) . phi(s_t) + H w_abs, so every RL
kernel runs unchanged on the shifted per-step weights and the constant is added where a
return is reported: [`LinearReward.step_weights`][soaprl.objectives.reward.LinearReward.step_weights] is the
one place that gives both. Format 2 records the absorbing weight; format-1 files (no absorbing end) still
read.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, features_input
from soaprl.jsonio import read_artifact, write_artifact

REWARD_KIND = "soaprl-linear-reward"
REWARD_FORMAT = 2
"""2: optional ``absorbing`` {w, horizon} and ``ensemble``; 1 is read as a reward without an
absorbing end."""


@dataclass
class LinearReward:
    """A linear reward over state features; ``scale`` multiplies w . phi (normalization)."""

    spec: RBFSpec
    """Reward features."""
    w: np.ndarray
    """Weights, shape (n_features,)."""
    task: str
    """Task the reward belongs to (``cartpole``, ``visual-servo``)."""
    method: str = "soap"
    """How it was learned."""
    scale: float = 1.0
    """Normalization factor applied to w . phi (the learners report theirs)."""
    sessions: list[str] = field(default_factory=list)
    """Content hashes of the sessions it came from."""
    config: dict[str, Any] = field(default_factory=dict)
    """The learner's configuration and diagnostics."""
    task_hash: str | None = None
    """SHA-256 of the task file the sessions were taught on (None: a built-in task)."""
    w_abs: float | None = None
    """Weight of the absorbing state an early-ended episode spends its remaining steps in
    (None: no absorbing end, the paper's reward); scaled by ``scale`` like ``w``."""
    horizon: int | None = None
    """H, the step cap the absorbing end pads an episode up to (the teaching episodes' cap)."""
    ensemble: np.ndarray | None = None
    """Bootstrap members of the reward, (members, n_features [+ 1 with an absorbing end: its
    weight last]), with ``scale``: the same learner on resampled comparisons
    (`soaprl.objectives.ensemble`); None: the reward alone. RL's ``consensus`` reads them."""

    def __post_init__(self) -> None:
        self.w = np.asarray(self.w, dtype=np.float64).reshape(-1)
        if self.w.shape[0] != self.spec.n_features:
            raise SoaprlError(
                f"reward has {self.w.shape[0]} weights, its feature spec has {self.spec.n_features}"
            )
        if not np.all(np.isfinite(self.w)) or not np.isfinite(self.scale):
            raise SoaprlError("reward weights must be finite")
        _check_magnitude(self.w, self.scale, self.w_abs, self.horizon)
        if (self.w_abs is None) != (self.horizon is None):
            raise SoaprlError("an absorbing end needs both its weight and a horizon")
        if self.w_abs is not None:
            self.w_abs = float(self.w_abs)
            if not np.isfinite(self.w_abs):
                raise SoaprlError("the absorbing weight must be finite")
            if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or self.horizon < 1:
                raise SoaprlError(f"the absorbing horizon must be an integer >= 1, got {self.horizon!r}")
            self.horizon = int(self.horizon)
            check_absorbing_spec(self.spec)
        if self.ensemble is not None:
            e = np.asarray(self.ensemble, dtype=np.float64)
            width = self.spec.n_features + (self.w_abs is not None)
            if e.ndim != 2 or e.shape[0] < 2 or e.shape[1] != width:
                raise SoaprlError(f"reward ensemble must be (members >= 2, {width}), got "
                                  f"{tuple(e.shape)}")
            if not np.all(np.isfinite(e)):
                raise SoaprlError("reward ensemble weights must be finite")
            for row in e:
                _check_magnitude(row[:self.spec.n_features], self.scale,
                                 None if self.w_abs is None else row[-1], self.horizon)
            self.ensemble = e

    @property
    def absorbing(self) -> bool:
        """True when the reward has an absorbing end of episode."""
        return self.w_abs is not None

    def step_weights(self, horizon: int | None = None) -> tuple[np.ndarray, float]:
        """(per-step weights, return offset) the RL engines use: return = sum_t w' . phi(s_t) + c.

        Without an absorbing end: (scale w, 0). With one: (scale (w - w_abs), scale H w_abs),
        H = ``horizon`` (the cap of the episodes being run; default the reward's own), which
        equals sum_t w . phi(s_t) + (H - t_end) w_abs on normalized features.
        """
        if self.w_abs is None:
            return self.effective_w, 0.0
        h = self.horizon if horizon is None else int(horizon)
        return self.scale * (self.w - self.w_abs), float(self.scale * self.w_abs * h)

    @property
    def stacked_w(self) -> np.ndarray:
        """w, then w_abs with an absorbing end: the layout of a learner's solution and of the
        `ensemble` rows."""
        return self.w if self.w_abs is None else np.append(self.w, self.w_abs)

    def member_step_weights(self, horizon: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """`step_weights` of every ensemble member: ((members, n_features), (members,))."""
        if self.ensemble is None:
            raise SoaprlError("the reward has no ensemble (learn-reward --ensemble K)")
        n = self.spec.n_features
        if self.w_abs is None:
            return self.scale * self.ensemble, np.zeros(self.ensemble.shape[0])
        h = self.horizon if horizon is None else int(horizon)
        w_abs = self.ensemble[:, n]
        return (self.scale * (self.ensemble[:, :n] - w_abs[:, None]),
                self.scale * w_abs * float(h))

    @property
    def effective_w(self) -> np.ndarray:
        """scale * w, the weights actually applied to the features."""
        return self.scale * self.w

    def __call__(self, state: np.ndarray) -> float:
        """r(s) for one state (one [s, a] row for features that read the action)."""
        return float(self.effective_w @ self.spec(state))

    def batch(self, states: np.ndarray, actions: np.ndarray | None = None) -> np.ndarray:
        """r(s) for each row of ``states`` (r(s, a) with ``actions``, for features that read
        the action: `soaprl.features.features_input`)."""
        return self.spec.batch(features_input(self.spec, states, actions)) @ self.effective_w

    def step_reward(self, states: np.ndarray) -> np.ndarray:
        """Per-step reward RL is run on: (w - w_abs) . phi(s) with an absorbing end, else r(s).

        Its episode sum plus the constant of
        [`step_weights`][soaprl.objectives.reward.LinearReward.step_weights] is
        [`episode_return`][soaprl.objectives.reward.LinearReward.episode_return]; under discounting it is the
        absorbing state's reward shifted to 0 (a constant apart).
        """
        return self.spec.batch(states) @ self.step_weights()[0]

    def episode_return(self, states: np.ndarray, horizon: int | None = None,
                       actions: np.ndarray | None = None) -> float:
        """Sum of r over a trajectory's states (and actions, for features that read them), plus
        its absorbing steps up to the horizon."""
        ret = float(self.batch(states, actions).sum()) if len(states) else 0.0
        if self.w_abs is not None:
            h = self.horizon if horizon is None else int(horizon)
            ret += self.scale * self.w_abs * max(h - len(states), 0)
        return ret

    def check_task(self, task: str, spec: RBFSpec | None = None, *,
                   task_hash: str | None = None) -> None:
        """Refuse, in one line, a reward of another task, feature spec or task-file version."""
        if self.task != task:
            raise SoaprlError(f"reward is for task {self.task!r}, not {task!r}")
        if task_hash is not None and self.task_hash is not None and self.task_hash != task_hash:
            raise SoaprlError(f"reward was learned on another version of the {task} task file "
                              f"(hash {self.task_hash[:10]} != {task_hash[:10]})")
        if spec is not None and not self.spec.same_as(spec):
            raise SoaprlError(
                f"reward feature spec ({self.spec.n_features} features over dims "
                f"{list(self.spec.dims)}) does not match the {task} task's "
                f"({spec.n_features} over {list(spec.dims)})"
            )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready body."""
        return {
            "task": self.task,
            "method": self.method,
            "spec": self.spec.to_dict(),
            "w": self.w.tolist(),
            "scale": self.scale,
            "sessions": list(self.sessions),
            "config": self.config,
            # Only for task files, so built-in rewards keep their bodies (and identity hashes).
            **({"task_hash": self.task_hash} if self.task_hash is not None else {}),
            # Only with an absorbing end, so format-1 bodies keep their identity hashes.
            **({"absorbing": {"w": self.w_abs, "horizon": self.horizon}}
               if self.w_abs is not None else {}),
            # Only with an ensemble, so rewards without one keep their identity hashes.
            **({"ensemble": self.ensemble.tolist()} if self.ensemble is not None else {}),
        }

    def identity_hash(self) -> str:
        """SHA-256 of the body's canonical JSON: the reward's identity in keys and results.

        The file's header (package version, time) is left out, so the same reward read from
        two files has one identity.
        """
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()

    @classmethod
    def from_dict(cls, body: dict[str, Any]) -> LinearReward:
        """Inverse of [`to_dict`][soaprl.objectives.reward.LinearReward.to_dict]; a malformed body raises a
        one-line SoaprlError."""
        w = body.get("w")
        # Numbers only: np.asarray would read null as one NaN weight and "1.0" as 1.0.
        if not isinstance(w, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in w):
            found = "a list holding non-numbers" if isinstance(w, list) else type(w).__name__
            raise SoaprlError(f"malformed reward (w must be a list of numbers, got {found})")
        try:
            return cls(
                spec=RBFSpec.from_dict(body["spec"]),
                w=np.asarray(w, dtype=np.float64),
                task=str(body["task"]),
                method=str(body.get("method", "unknown")),
                scale=_number(body.get("scale", 1.0), "scale"),
                sessions=list(body.get("sessions", [])),
                config=dict(body.get("config", {})),
                task_hash=None if body.get("task_hash") is None else str(body["task_hash"]),
                w_abs=None if body.get("absorbing") is None else float(body["absorbing"]["w"]),
                horizon=None if body.get("absorbing") is None else body["absorbing"]["horizon"],
                ensemble=_ensemble(body.get("ensemble")),
            )
        except SoaprlError:
            raise
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise SoaprlError(f"malformed reward ({exc})") from None

    def save(self, path: str | Path) -> Path:
        """Write as a versioned JSON file."""
        return write_artifact(path, REWARD_KIND, REWARD_FORMAT, self.to_dict())

    @classmethod
    def load(
        cls, path: str | Path, *, task: str | None = None, spec: RBFSpec | None = None,
        task_hash: str | None = None,
    ) -> LinearReward:
        """Read a reward file; with ``task``/``spec``/``task_hash`` given, refuse one that does not fit."""
        doc = read_artifact(path, REWARD_KIND, REWARD_FORMAT)
        try:
            reward = cls.from_dict(doc)
        except SoaprlError as exc:
            raise SoaprlError(f"{path}: {exc}") from None
        if task is not None:
            try:
                reward.check_task(task, spec, task_hash=task_hash)
            except SoaprlError as exc:
                raise SoaprlError(f"{path}: {exc}") from None
        return reward


#: The largest return a reward may pay over one episode: far above any learned reward's, and
#: far enough below float64's range (1.8e308) that sums, means and JSON stay finite numbers.
MAX_RETURN = 1e250


def _check_magnitude(w: np.ndarray, scale: float, w_abs: float | None, horizon: int | None) -> None:
    """Refuse weights whose return over a longest episode is not a finite number, before any
    training (1e308 weights would train to the end and then fail to write the results)."""
    from soaprl.limits import MAX_STEPS

    with np.errstate(over="ignore", invalid="ignore"):  # inf is the answer here, not a warning
        per_step = float(np.sum(np.abs(w)) * abs(scale)) + abs(float(w_abs or 0.0) * scale)
        longest = per_step * max(MAX_STEPS, int(horizon or 0))
    if not longest <= MAX_RETURN:
        raise SoaprlError(f"reward weights too large: |scale * w| sums to {per_step:.3g} per step, "
                          f"a return over {MAX_STEPS:,} steps could exceed {MAX_RETURN:g}")


def _ensemble(value: Any) -> np.ndarray | None:
    """A body's ``ensemble`` (a list of lists of numbers) as an array; None when absent."""
    if value is None:
        return None
    if not isinstance(value, list) or not all(
            isinstance(row, list) and all(isinstance(v, int | float) and not isinstance(v, bool)
                                          for v in row) for row in value):
        raise SoaprlError("malformed reward (ensemble must be a list of lists of numbers)")
    if len({len(row) for row in value}) > 1:
        raise SoaprlError("malformed reward (ensemble rows differ in length)")
    return np.asarray(value, dtype=np.float64)


def _number(value: Any, what: str) -> float:
    """A JSON number as a float; a string such as ``"1"``, a bool or null is refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SoaprlError(f"malformed reward ({what} must be a number, got {type(value).__name__} "
                          f"{value!r:.40})")
    try:
        return float(value)
    except OverflowError:
        raise SoaprlError(f"malformed reward ({what} is beyond a float's range)") from None


def check_absorbing_spec(spec: RBFSpec) -> None:
    """Refuse an absorbing end over features that are not normalized.

    The shift w - w_abs (and the padded count H - t_end standing for the absorbing feature)
    relies on each phi(s) summing to 1; unnormalized features would pay the absorbing state
    a different amount than the shift assumes.
    """
    if not spec.normalized:
        raise SoaprlError("an absorbing end of episode needs normalized reward features "
                          "(each phi(s) sums to 1); set normalized = true or absorbing = false")
