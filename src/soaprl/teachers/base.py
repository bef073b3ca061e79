"""The Teacher protocol and the simulated teacher built on a reference controller."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.trajectory import Episode


@runtime_checkable
class Teacher(Protocol):
    """Who teaches: a simulated teacher or a person. Lives outside the environment."""

    def start_episode(self, index: int, initial_state: np.ndarray) -> None:
        """Called before episode ``index`` starts."""

    def correction(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """h in {-1, 0, +1} per action dimension (int8) for the current step."""

    def preference(self, episode: Episode, previous: Episode) -> int:
        """+1 if ``episode`` was better than ``previous``, -1 if worse, 0 if can't tell."""

    def green_light(self, episodes: Sequence[Episode]) -> bool:
        """True when satisfied with the policy after the latest episode."""

    # A teacher may end the session early by raising TeachingStopped from start_episode,
    # correction or preference (never green_light: by then the episode is to be kept).


class TeachingStopped(SoaprlError):
    """The teacher ended the session early (a person pressed Esc); finished episodes are saved.

    ``episode`` is the index of the episode that was running (and is not kept) or, when the
    teacher stopped between episodes, of the episode that would have come next.
    """

    def __init__(self, episode: int, during_episode: bool) -> None:
        self.episode = episode
        self.during_episode = during_episode
        saved = ("no episode is saved yet" if episode == 0 else "episode 0 is saved" if episode == 1
                 else f"episodes 0-{episode - 1} are saved")
        where = (f"during episode {episode}, which is not kept" if during_episode
                 else f"before episode {episode}")
        super().__init__(
            f"teaching ended by the teacher {where}; {saved}; continue with --resume SESSION.db"
        )


@dataclass(frozen=True)
class TeacherNoise:
    """All noise knobs of a simulated teacher in one place."""

    feedback_p0: float = 0.6
    """Probability of giving feedback at the session's first step."""
    feedback_decay: float = 0.0003
    """k in p0 * exp(-k t), t the steps taught so far in the session."""
    flip_prob: float = 0.1
    """Probability that a correction's sign is flipped."""
    delay_steps: int = 0
    """Reaction delay: the correction at step t judges the state and action of step t - d."""
    dead_zone: float = 0.05
    """No correction when |a_ref - a| is below this."""
    preference_mistake: float = 0.05
    """Probability that a preference is flipped."""
    equal_threshold: float = 0.0
    """'Can't tell' (p = 0) when the two outcomes differ by at most this."""
    max_episodes: int = 100
    """Green light at the latest after this many episodes."""

    def __post_init__(self) -> None:
        for name in ("feedback_p0", "flip_prob", "preference_mistake"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise SoaprlError(f"teacher noise {name} must be in [0, 1], got {v}")
        for name in ("feedback_decay", "dead_zone", "equal_threshold"):
            if getattr(self, name) < 0:
                raise SoaprlError(f"teacher noise {name} must be >= 0")
        if self.delay_steps < 0 or self.max_episodes < 1:
            raise SoaprlError("teacher noise: delay_steps >= 0 and max_episodes >= 1 required")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


#: Named presets. ``human-like`` adds 0.2 s of reaction delay at the cart-pole's 50 Hz; tasks
#: with another step rate rescale ``delay_steps`` with :func:`preset`'s ``dt``.
PRESETS: dict[str, TeacherNoise] = {
    "oracle": TeacherNoise(feedback_p0=0.6, flip_prob=0.0, preference_mistake=0.0),
    "noisy": TeacherNoise(),
    "human-like": TeacherNoise(delay_steps=10),
}
HUMAN_REACTION_S = 0.2


def preset(name: str, dt: float = 0.02, **overrides: Any) -> TeacherNoise:
    """The named noise preset for a task stepping every ``dt`` seconds, with overrides."""
    if name not in PRESETS:
        raise SoaprlError(f"unknown teacher {name!r}; choose from {', '.join(PRESETS)}")
    noise = PRESETS[name]
    if noise.delay_steps:
        noise = replace(noise, delay_steps=int(round(HUMAN_REACTION_S / dt)))
    return replace(noise, **overrides)


class ReferenceTeacher:
    """A simulated teacher: corrections toward a reference controller, preferences by outcome.

    Corrections are sign(a_ref - a) per action dimension outside the dead zone, given with
    probability p0 exp(-k t), flipped with ``flip_prob``, and judged on the state and action
    ``delay_steps`` steps back. Preferences compare ``outcome(episode)`` (higher is better).
    The green light comes when ``satisfied(episode)`` holds for the latest episode or after
    ``max_episodes``.
    """

    def __init__(
        self,
        controller: Callable[[np.ndarray], np.ndarray],
        noise: TeacherNoise,
        rng: np.random.Generator,
        *,
        outcome: Callable[[Episode], float],
        satisfied: Callable[[Episode], bool],
    ) -> None:
        self.controller = controller
        self.noise = noise
        self.rng = rng
        self.outcome = outcome
        self.satisfied = satisfied
        self.steps_taught = 0
        self._pending: deque[tuple[np.ndarray, np.ndarray]] = deque()

    def start_episode(self, index: int, initial_state: np.ndarray) -> None:
        """Forget what was seen in the previous episode (the delay line restarts)."""
        self._pending.clear()

    def correction(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The (possibly delayed, missing or flipped) correction for this step."""
        n = self.noise
        action = np.atleast_1d(np.asarray(action, dtype=np.float64))
        self._pending.append((np.array(state, dtype=np.float64), action.copy()))
        t = self.steps_taught
        self.steps_taught += 1
        h = np.zeros(action.shape[0], dtype=np.int8)
        if len(self._pending) <= n.delay_steps:
            return h
        seen_state, seen_action = self._pending.popleft()
        # Draw every random number every step so the stream does not depend on the outcome.
        give = self.rng.random() < n.feedback_p0 * math.exp(-n.feedback_decay * t)
        flips = self.rng.random(action.shape[0]) < n.flip_prob
        if not give:
            return h
        diff = np.atleast_1d(self.controller(seen_state)) - seen_action
        h = np.where(np.abs(diff) > n.dead_zone, np.sign(diff), 0.0).astype(np.int8)
        return np.where(flips, -h, h).astype(np.int8)

    def preference(self, episode: Episode, previous: Episode) -> int:
        """Compare the true outcomes; ties within ``equal_threshold`` give 0."""
        diff = self.outcome(episode) - self.outcome(previous)
        mistake = self.rng.random() < self.noise.preference_mistake
        if abs(diff) <= self.noise.equal_threshold:
            return 0
        p = 1 if diff > 0 else -1
        return -p if mistake else p

    def green_light(self, episodes: Sequence[Episode]) -> bool:
        """Satisfied with the latest episode, or out of patience."""
        return bool(episodes) and (
            self.satisfied(episodes[-1]) or len(episodes) >= self.noise.max_episodes
        )
