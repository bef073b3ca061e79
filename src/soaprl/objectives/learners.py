"""The seam every objective learner plugs into, the registry by name, shared input checks.

A learner turns recorded teaching sessions into a [`LinearReward`][soaprl.objectives.reward.LinearReward]. All
of them see the same validated input (`check_sessions`) and, except SOAP (which must reproduce the
online weights exactly), the same length-normalized feature counts
(`trajectory_features`).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session


@runtime_checkable
class ObjectiveLearner(Protocol):
    """Learns a linear reward from one or more recorded teaching sessions."""

    name: str
    """Registry name, recorded as the reward's ``method``."""

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """A reward over ``spec`` explaining ``sessions``; bad input raises SoaprlError."""
        ...


#: name -> "module:class"; imported on demand so the registry costs nothing to import.
_REGISTRY: dict[str, str] = {
    "soap": "soaprl.objectives.soap:SoapLearner",
    "reirl": "soaprl.objectives.reirl:ReirlLearner",
    "reirlp": "soaprl.objectives.reirl:ReirlpLearner",
    "perceptron": "soaprl.objectives.perceptron:PerceptronLearner",
    "bt": "soaprl.objectives.bt:BradleyTerryLearner",
}


#: Learners that also roll the task's env out (REIRL on the Boularias construction, issue 26):
#: found by `get_learner`, but not among `learner_names`, whose learners learn from the
#: recorded sessions alone (every task's tests and the robustness rows iterate those).
_SAMPLING: dict[str, str] = {
    "reirl-boularias": "soaprl.objectives.reirl_boularias:BoulariasLearner",
    "reirlp-boularias": "soaprl.objectives.reirl_boularias:BoulariasPLearner",
}


#: The learner recommended to new users and the task-file default (docs/objectives.md,
#: "Defaults"): SOAP with the bounded step per comparison and the green light's comparisons.
#: The paper's update stays available as ``{"update": "paper"}`` (the paper figures run it).
RECOMMENDED_SOAP: dict[str, Any] = {"update": "bounded", "green_light": True}


def learner_names() -> tuple[str, ...]:
    """Names of the registered learners."""
    return tuple(_REGISTRY)


def get_learner(name: str, config: Any = None) -> ObjectiveLearner:
    """The learner called ``name`` (with its config dataclass, or defaults)."""
    where = _REGISTRY.get(name) or _SAMPLING.get(name)
    if where is None:
        raise SoaprlError(f"unknown method {name!r}; choose from {', '.join(_REGISTRY)}")
    module, cls = where.split(":")
    factory = getattr(importlib.import_module(module), cls)
    if isinstance(config, Mapping):
        # Options as a dict (a TOML table, a job payload): build the learner's own config type.
        default = factory()
        try:
            config = type(default.config)(**config)
        except TypeError as exc:
            raise SoaprlError(f"bad {name} options: {exc}") from None
    return _Identified(factory() if config is None else factory(config))


class _Identified:
    """A learner whose rewards carry the sessions' task-file hash (see `task_hash_of`)."""

    def __init__(self, learner: ObjectiveLearner) -> None:
        self.learner = learner
        self.name = learner.name

    @property
    def config(self) -> Any:
        """The wrapped learner's configuration."""
        return getattr(self.learner, "config", None)

    def learn(self, sessions: Sequence[Session], spec: RBFSpec) -> LinearReward:
        """The wrapped learner's reward, stamped with the sessions' task-file hash."""
        from soaprl.objectives.early_end import early_end_check

        reward = self.learner.learn(sessions, spec)
        if not (np.all(np.isfinite(reward.w)) and np.isfinite(reward.w_abs or 0.0)):
            raise SoaprlError(f"{self.name} learned non-finite weights from these sessions (its "
                              "optimization diverged); teach more episodes or use another method")
        if reward.task_hash is None:
            reward.task_hash = task_hash_of(sessions)
        # Recorded, so inspect and train can warn from the reward file alone.
        reward.config = {**reward.config, "early_end": early_end_check(reward, sessions)}
        return reward


def task_hash_of(sessions: Sequence[Session]) -> str | None:
    """The task-file hash the sessions were recorded with (None: a built-in task)."""
    hashes = {s.config.get("task_hash") for s in sessions}
    return hashes.pop() if len(hashes) == 1 else None


def session_label(session: Session, position: int) -> str:
    """How messages name a session: its file, else its position and hash prefix."""
    return session.path or f"session #{position} ({session.content_hash[:12]})"


def check_sessions(sessions: Sequence[Session], spec: RBFSpec) -> str:
    """Refuse unusable input in one line; return the sessions' common task name.

    Every learner needs at least one session, all of one task, each with at least two
    episodes (zeta_0 and one episode compared with it), with finite states that fit ``spec``.
    """
    sessions = list(sessions)
    if not sessions:
        raise SoaprlError("no sessions given: learning a reward needs at least one session file")
    tasks = {s.task for s in sessions}
    if len(tasks) > 1:
        listing = ", ".join(f"{session_label(s, i)}: {s.task}" for i, s in enumerate(sessions))
        raise SoaprlError(
            f"sessions of different tasks mixed ({listing}); learn one task at a time"
        )
    versions = {s.config.get("task_hash") for s in sessions}
    if len(versions) > 1:
        listing = ", ".join(f"{session_label(s, i)}: {str(s.config.get('task_hash'))[:10]}"
                            for i, s in enumerate(sessions))
        raise SoaprlError(f"sessions of different versions of the task file mixed ({listing})")
    for i, s in enumerate(sessions):
        label = session_label(s, i)
        if len(s.episodes) < 2:
            raise SoaprlError(
                f"{label} has {len(s.episodes)} finished episode(s); learning a reward needs at "
                "least two (zeta_0 and one episode compared with it)"
            )
        for ep in s.episodes:
            states = np.asarray(ep.states)
            if states.ndim != 2 or states.shape[0] == 0:
                raise SoaprlError(f"{label}: episode {ep.index} has no recorded states")
            if states.shape[1] != spec.state_size:
                raise SoaprlError(
                    f"{label}: episode {ep.index} has states of size {states.shape[1]}, the "
                    f"reward features expect {spec.state_size}"
                )
            if not np.all(np.isfinite(states)):
                raise SoaprlError(f"{label}: episode {ep.index} holds NaN or inf states")
            if ep.preference not in (-1, 0, 1):
                raise SoaprlError(
                    f"{label}: episode {ep.index} has preference {ep.preference}; "
                    "expected -1, 0 or +1"
                )
    return tasks.pop()


@dataclass(frozen=True)
class TrajectoryFeatures:
    """Length-normalized feature counts f(zeta) = Phi(zeta) / T_ref of every episode."""

    features: tuple[np.ndarray, ...]
    """Per session, an (n_episodes, n_features) array of f(zeta_j)."""
    t_ref: int
    """The normalizer: the longest recorded episode (steps)."""

    @property
    def scale(self) -> float:
        """Per-step factor: a reward w over f is the per-step reward (w / T_ref) . phi(s)."""
        return 1.0 / self.t_ref


def trajectory_features(sessions: Sequence[Session], spec: RBFSpec,
                        horizon: int | None = None) -> TrajectoryFeatures:
    """f(zeta) = Phi(zeta) / T_ref for every episode, T_ref the longest episode.

    Normalized RBF features sum to 1 per step, so Phi(zeta) sums to the episode length and
    reaches thousands; dividing every episode by the same T_ref keeps the exponents of
    exp(theta . f) of order |theta| while keeping the differences in length that tell a
    long balance from an early fall (a per-episode mean would erase them). With an absorbing
    ``horizon`` H (`soaprl.objectives.absorbing`) each f gains the absorbing count as a
    last entry and T_ref is H (every padded episode lasts H steps).
    """
    from soaprl.objectives.absorbing import episode_phi

    t_ref = max(ep.length for s in sessions for ep in s.episodes)
    if horizon is not None:
        t_ref = max(t_ref, int(horizon))
    feats = tuple(
        np.stack([episode_phi(spec, ep.states, horizon, ep.actions) for ep in s.episodes]) / t_ref
        for s in sessions
    )
    return TrajectoryFeatures(feats, int(t_ref))
