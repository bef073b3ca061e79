"""Linear policy a = clip(theta . f(s)) over RBF features, one row of theta per action."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.jsonio import read_artifact, write_artifact

POLICY_KIND = "soaprl-linear-policy"
POLICY_FORMAT = 1


class LinearPolicy:
    """a = clip(theta @ f(s), low, high); ``theta`` has shape (action_dim, n_features)."""

    def __init__(
        self,
        spec: RBFSpec,
        theta: np.ndarray | None = None,
        *,
        action_dim: int = 1,
        low: float = -1.0,
        high: float = 1.0,
    ) -> None:
        self.spec = spec
        if theta is None:
            theta = np.zeros((action_dim, spec.n_features))
        theta = np.array(theta, dtype=np.float64)
        if theta.ndim == 1:
            theta = theta[None, :]
        if theta.shape[1] != spec.n_features:
            raise SoaprlError(
                f"policy weights have {theta.shape[1]} features, the spec has {spec.n_features}"
            )
        if not np.all(np.isfinite(theta)):
            raise SoaprlError("policy weights must be finite")
        self.theta = theta
        if isinstance(low, bool) or isinstance(high, bool) or not (
                isinstance(low, int | float) and isinstance(high, int | float)):
            raise SoaprlError(f"policy action bounds must be numbers, got low {low!r}, high {high!r}")
        if not (np.isfinite(low) and np.isfinite(high) and low < high):
            raise SoaprlError(f"policy action bounds must be finite with low < high, got low {low}, "
                              f"high {high}")
        self.low = float(low)
        self.high = float(high)

    @property
    def action_dim(self) -> int:
        """Number of action dimensions."""
        return int(self.theta.shape[0])

    def act_features(self, f: np.ndarray) -> np.ndarray:
        """Action for precomputed features ``f``."""
        return np.clip(self.theta @ f, self.low, self.high)

    def predict(self, state: np.ndarray) -> np.ndarray:
        """Action for ``state``, shape (action_dim,)."""
        return self.act_features(self.spec(state))

    def copy(self) -> LinearPolicy:
        """An independent copy."""
        return LinearPolicy(self.spec, self.theta.copy(), low=self.low, high=self.high)

    def to_dict(self) -> dict:
        """JSON-ready body (spec, weights, bounds)."""
        return {
            "spec": self.spec.to_dict(),
            "theta": self.theta.tolist(),
            "low": self.low,
            "high": self.high,
        }

    @classmethod
    def from_dict(cls, body: dict) -> LinearPolicy:
        """Inverse of [`to_dict`][soaprl.policy.LinearPolicy.to_dict]."""
        try:
            return cls(
                RBFSpec.from_dict(body["spec"]),
                np.asarray(body["theta"], dtype=np.float64),
                low=body.get("low", -1.0),
                high=body.get("high", 1.0),
            )
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            if isinstance(exc, SoaprlError):
                raise
            raise SoaprlError(f"malformed policy: {exc}") from None

    def save(self, path: str | Path) -> Path:
        """Write the policy as a versioned JSON file."""
        return write_artifact(path, POLICY_KIND, POLICY_FORMAT, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> LinearPolicy:
        """Read a policy written by [`save`][soaprl.policy.LinearPolicy.save]."""
        return cls.from_dict(read_artifact(path, POLICY_KIND, POLICY_FORMAT))
