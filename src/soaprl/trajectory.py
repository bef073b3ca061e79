"""Typed records of taught episodes, shared by teachers, sessions and objective learners."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Episode:
    """One taught episode zeta_j: the states visited, the actions taken, the corrections given.

    Row t of ``states`` is the state the action of row t was taken in; ``corrections`` holds
    h in {-1, 0, +1} per action dimension at each step.
    """

    index: int
    """Position in the session, from 0."""
    states: np.ndarray
    """(T, state_size) float64."""
    actions: np.ndarray
    """(T, action_dim) float64, the executed (clipped) actions."""
    corrections: np.ndarray
    """(T, action_dim) int8 corrections h."""
    baseline_return: float
    """Return under the task's engineered reward (steps balanced for the cart-pole)."""
    terminated: bool
    """True when the episode ended by failure rather than the step cap or fixed duration."""
    preference: int = 0
    """p_j in {-1, 0, +1} against the previous episode; 0 for the first or can't tell."""
    green_light: bool = False
    """True when the teacher was satisfied after this episode."""
    extra: dict = field(default_factory=dict)
    """Task-specific scalars (e.g. mean tracking error), JSON-ready."""

    @property
    def length(self) -> int:
        """Number of steps T."""
        return int(self.states.shape[0])

    @property
    def n_corrections(self) -> int:
        """Number of nonzero corrections over all action dimensions."""
        return int(np.count_nonzero(self.corrections))


@dataclass(frozen=True)
class Session:
    """A recorded teaching run (Algorithm 3) as read back from its session file."""

    task: str
    """Task name (``cartpole``, ``visual-servo``)."""
    episodes: tuple[Episode, ...]
    """The finished episodes zeta_0 .. zeta_E, in order."""
    weights: tuple[np.ndarray, ...]
    """SOAP weights w after each episode (w_1 repeated after the first episode)."""
    w_init: np.ndarray
    """w_1, the SOAP weights the run started from (zero, or an earlier run's reward)."""
    soap_alpha: float
    """The SOAP step size alpha of eq. 5."""
    policy_theta: np.ndarray | None
    """Policy weights after the last finished episode (None if no episode finished)."""
    psi: np.ndarray | None
    """Human-feedback model weights after the last finished episode."""
    config: dict
    """The run's full configuration (task, teacher, COACH, features, seed, version)."""
    content_hash: str
    """SHA-256 over the recorded episodes, to name the session in provenance."""
    path: str = ""
    """Where it was read from."""
    pending: Episode | None = None
    """An episode committed when its steps ended whose answers (preference, green light) are
    not all given yet (the teacher left at its question; schema 3). Not among ``episodes``:
    nothing has judged it; resuming the session asks its questions first."""
