"""`LinearReward`: r(s) = w . phi(s) over an RBF feature spec, with provenance, as JSON."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.jsonio import read_artifact, write_artifact

REWARD_KIND = "soaprl-linear-reward"
REWARD_FORMAT = 1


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

    def __post_init__(self) -> None:
        self.w = np.asarray(self.w, dtype=np.float64).reshape(-1)
        if self.w.shape[0] != self.spec.n_features:
            raise SoaprlError(
                f"reward has {self.w.shape[0]} weights, its feature spec has {self.spec.n_features}"
            )
        if not np.all(np.isfinite(self.w)) or not np.isfinite(self.scale):
            raise SoaprlError("reward weights must be finite")

    @property
    def effective_w(self) -> np.ndarray:
        """scale * w, the weights actually applied to the features."""
        return self.scale * self.w

    def __call__(self, state: np.ndarray) -> float:
        """r(s) for one state."""
        return float(self.effective_w @ self.spec(state))

    def batch(self, states: np.ndarray) -> np.ndarray:
        """r(s) for each row of ``states``."""
        return self.spec.batch(states) @ self.effective_w

    def episode_return(self, states: np.ndarray) -> float:
        """Sum of r over a trajectory's states."""
        return float(self.batch(states).sum()) if len(states) else 0.0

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
        """Inverse of :meth:`to_dict`; a malformed body raises a one-line SoaprlError."""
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
                scale=float(body.get("scale", 1.0)),
                sessions=list(body.get("sessions", [])),
                config=dict(body.get("config", {})),
                task_hash=None if body.get("task_hash") is None else str(body["task_hash"]),
            )
        except SoaprlError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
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
