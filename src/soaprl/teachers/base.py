"""The Teacher protocol and the simulated teacher built on a reference controller."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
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

    ``episode`` is the index of the episode that was running (and is not kept), of the
    episode whose questions were left open (``at_question``: it is kept, and resuming asks
    them), or, when the teacher stopped between episodes, of the episode that would have come
    next.
    """

    def __init__(self, episode: int, during_episode: bool, at_question: bool = False) -> None:
        self.episode = episode
        self.during_episode = during_episode
        #: Stopped at a question after ``episode``, which is saved (its questions come back).
        self.at_question = at_question
        kept = episode + 1 if at_question else episode
        saved = ("no episode is saved yet" if kept == 0 else "episode 0 is saved" if kept == 1
                 else f"episodes 0-{kept - 1} are saved")
        where = (f"during episode {episode}, which is not kept" if during_episode
                 else f"at the questions after episode {episode}, which are asked again on resume"
                 if at_question else f"before episode {episode}")
        super().__init__(
            f"teaching ended by the teacher {where}; {saved}; continue with --resume SESSION.db"
        )


@dataclass(frozen=True)
class TeacherNoise:
    """All settings of a simulated teacher in one place: its noise knobs, what it prefers."""

    feedback_p0: float = 0.6
    """Probability of giving feedback at the session's first step."""
    feedback_decay: float = 0.0003
    """k in p0 * exp(-k t), t the steps taught so far in the session (or the episodes, with
    ``decay_per = "episode"``)."""
    decay_per: str = "step"
    """What t in p0 * exp(-k t) counts: ``step`` (steps taught, COACH's public code) or
    ``episode`` (the episode's index, D-COACH's simulated teacher)."""
    flip_prob: float = 0.1
    """Probability that a correction's sign is flipped."""
    delay_steps: int = 0
    """Reaction delay: the correction at step t judges the state and action of step t - d."""
    dead_zone: float = 0.05
    """No correction when |a_ref - a| is below this."""
    preference_mistake: float = 0.05
    """Probability that a preference is flipped (B-Pref's eps_mistake)."""
    equal_threshold: float = 0.0
    """'Can't tell' (p = 0) when the two outcomes differ by at most this."""
    preference_beta: float = 0.0
    """B-Pref's beta: 0 prefers rationally (the higher outcome); beta > 0 draws the preference
    from P(episode preferred) = sigmoid(beta (R_episode - R_previous)) (softmax over the two)."""
    preference_gamma: float = 1.0
    """B-Pref's myopia gamma: an episode's score weighs its step t of T by gamma^(T-1-t) (the
    last step counts fully); 1 is the plain outcome. Per-step scores: the task teacher's
    ``step_rewards`` (a task file's env rewards), else the outcome spread evenly over the steps
    (exact for the cart-pole's steps; see `ReferenceTeacher.preference`)."""
    skip_eps: float = 0.0
    """B-Pref's eps_skip: no preference (p = 0) when both outcomes are at most eps_skip times the
    mean outcome of the last `BPREF_WINDOW` episodes."""
    equal_eps: float = 0.0
    """B-Pref's eps_equal: 'can't tell' (p = 0) when the outcomes differ by less than eps_equal
    times that mean."""
    max_episodes: int = 100
    """Green light at the latest after this many episodes."""
    criterion: str | None = None
    """What the preferences compare: one of the task teacher's named criteria
    (`ReferenceTeacher.criteria`; the cart-pole's: ``steps``, ``steady``); None: the
    teacher's default outcome."""
    anticipate: bool = False
    """Act on the present state predicted from what was perceived ``delay_steps`` ago (and from
    the known fixed start before anything is perceived), where the task's teacher can predict
    (`ReferenceTeacher.predict`); False: judge the delayed state itself."""

    def __post_init__(self) -> None:
        for name in ("feedback_p0", "flip_prob", "preference_mistake", "skip_eps", "equal_eps"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise SoaprlError(f"teacher noise {name} must be in [0, 1], got {v}")
        for name in ("feedback_decay", "dead_zone", "equal_threshold", "preference_beta"):
            if getattr(self, name) < 0:
                raise SoaprlError(f"teacher noise {name} must be >= 0")
        if not 0.0 < self.preference_gamma <= 1.0:
            raise SoaprlError(
                f"teacher noise preference_gamma must be in (0, 1], got {self.preference_gamma}")
        if self.decay_per not in ("step", "episode"):
            raise SoaprlError(f"teacher noise decay_per must be step or episode, got {self.decay_per!r}")
        if self.delay_steps < 0 or self.max_episodes < 1:
            raise SoaprlError("teacher noise: delay_steps >= 0 and max_episodes >= 1 required")
        if self.criterion is not None and (not isinstance(self.criterion, str) or not self.criterion):
            raise SoaprlError(f"teacher criterion must be a non-empty name, got {self.criterion!r}")

    @property
    def corrections_lag(self) -> bool:
        """Corrections concern a past state (a delay, not anticipated): COACH should spread
        their credit over the steps before (its credit assignment)."""
        return self.delay_steps > 0 and not self.anticipate

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


#: Named presets. ``human-like`` adds 0.2 s of reaction delay at the cart-pole's 50 Hz and judges
#: the state it saw that long ago; ``human-like-anticipating`` has the same delay but acts on the
#: present state it predicts (see `ReferenceTeacher`), as a person who has learned the
#: fixed start does. Tasks with another step rate rescale ``delay_steps`` with `preset`'s
#: ``dt``.
#:
#: The teacher models of the literature, with their published parameters:
#:
#: - ``bpref-*``: B-Pref's simulated preference teachers (Lee et al. 2021, ``get_label`` of
#:   rll-research/BPref): ``oracle`` (rational, no noise), ``stochastic`` (beta = 1),
#:   ``myopic`` (gamma = 0.9), ``skip`` (eps_skip = 0.1), ``equal`` (eps_equal = 0.1),
#:   ``mistake`` (eps_mistake = 0.1). Their corrections are the ``oracle`` teacher's, so only
#:   the preference model differs. B-Pref compares segments; here the session compares whole
#:   consecutive episodes, so a segment is an episode and its thresholds' segment / max steps
#:   is 1. A skipped query and an "equal" one are both recorded as p = 0 (can't tell).
#: - ``mistake-N``: the ``oracle`` teacher whose preferences are flipped with probability N%.
#: - ``d-coach``: D-COACH's simulated corrective teacher (Perez-Dattari et al.): feedback with
#:   probability alpha exp(-tau episode), (alpha, tau) = (0.6, 3e-4) as for its cart-pole,
#:   h = sign(a_teacher - a_agent) (no dead zone), each dimension flipped with error_prob =
#:   ``flip_prob`` (0.1 here; override it); preferences rational.
_ORACLE = TeacherNoise(feedback_p0=0.6, flip_prob=0.0, preference_mistake=0.0)
PRESETS: dict[str, TeacherNoise] = {
    "oracle": _ORACLE,
    "noisy": TeacherNoise(),
    "human-like": TeacherNoise(delay_steps=10),
    "human-like-anticipating": TeacherNoise(delay_steps=10, anticipate=True),
    "bpref-oracle": _ORACLE,
    "bpref-stochastic": replace(_ORACLE, preference_beta=1.0),
    "bpref-myopic": replace(_ORACLE, preference_gamma=0.9),
    "bpref-skip": replace(_ORACLE, skip_eps=0.1),
    "bpref-equal": replace(_ORACLE, equal_eps=0.1),
    "bpref-mistake": replace(_ORACLE, preference_mistake=0.1),
    **{f"mistake-{pct}": replace(_ORACLE, preference_mistake=pct / 100) for pct in (0, 5, 10, 20)},
    "d-coach": TeacherNoise(feedback_p0=0.6, feedback_decay=3e-4, decay_per="episode", flip_prob=0.1,
                            dead_zone=0.0, preference_mistake=0.0),
}
#: The B-Pref presets, in the order B-Pref lists them.
BPREF_PRESETS = ("bpref-oracle", "bpref-stochastic", "bpref-myopic", "bpref-skip", "bpref-equal",
                 "bpref-mistake")
#: B-Pref's thresholds scale with the mean true return of the last this many episodes.
BPREF_WINDOW = 10
HUMAN_REACTION_S = 0.2


def preset(name: str, dt: float = 0.02, **overrides: Any) -> TeacherNoise:
    """The named noise preset for a task stepping every ``dt`` seconds, with overrides."""
    if name not in PRESETS:
        raise SoaprlError(f"unknown teacher {name!r}; choose from {', '.join(PRESETS)}")
    noise = PRESETS[name]
    if noise.delay_steps:
        noise = replace(noise, delay_steps=int(round(HUMAN_REACTION_S / dt)))
    return replace(noise, **overrides)


def myopic_score(outcome: float, length: int, gamma: float, rewards: np.ndarray | None = None) -> float:
    """B-Pref's myopic return sum_t gamma^(T-1-t) r_t of a T-step episode: of its per-step
    ``rewards`` when given, else of its outcome R spread evenly (r_t = R/T)."""
    if rewards is not None:
        r = np.asarray(rewards, dtype=np.float64)
        return float(np.sum(r * gamma ** np.arange(r.shape[0] - 1, -1, -1.0)))
    if length <= 0:
        return 0.0
    if gamma == 1.0:
        return float(outcome)
    return float(outcome) / length * (1.0 - gamma**length) / (1.0 - gamma)


def _sigmoid(x: float) -> float:
    # softmax([S_previous, S_episode])[1], without overflow for large |x|.
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    z = math.exp(x)
    return z / (1.0 + z)


Criterion = Callable[[Episode], float]
"""A preference criterion: a score of an episode, higher is better."""
Predictor = Callable[[np.ndarray, Sequence[np.ndarray]], np.ndarray]
StepRewards = Callable[[Episode], np.ndarray]
"""``step_rewards(episode)``: the per-step rewards whose sum is the episode's outcome."""
"""``predict(state, actions)``: the state after applying ``actions`` in turn from ``state``."""


class ReferenceTeacher:
    """A simulated teacher: corrections toward a reference controller, preferences by outcome.

    Corrections are sign(a_ref - a) per action dimension outside the dead zone, given with
    probability p0 exp(-k t), flipped with ``flip_prob``. The teacher perceives the state and
    action of ``delay_steps`` steps back. Without ``anticipate`` it judges those (a_ref of the
    old state against the old action) and says nothing in an episode's first ``delay_steps``
    steps. With ``anticipate`` it acts on the present instead: the state ``predict`` (the
    task's model of its dynamics) gives from the perceived state, holding the perceived action
    (later ones are not seen yet), judged against that action. In the first ``delay_steps``
    steps, before anything is perceived, it predicts from the known fixed start with the
    actions it saw at those steps in the previous episode (zeros before the first) and judges
    against those: a person who knows the start and has watched how the robot begins.

    Preferences compare ``outcome(episode)`` (higher is better), or the named criterion
    ``noise.criterion`` of ``criteria``. The green light comes when ``satisfied(episode)``
    holds for the latest episode or after ``max_episodes``.
    """

    def __init__(
        self,
        controller: Callable[[np.ndarray], np.ndarray],
        noise: TeacherNoise,
        rng: np.random.Generator,
        *,
        outcome: Criterion,
        satisfied: Callable[[Episode], bool],
        criteria: Mapping[str, Criterion] | None = None,
        predict: Predictor | None = None,
        step_rewards: StepRewards | None = None,
    ) -> None:
        self.controller = controller
        self.noise = noise
        self.rng = rng
        self.satisfied = satisfied
        self.criteria: dict[str, Criterion] = dict(criteria or {})
        """Named preference criteria this teacher can use (``noise.criterion``)."""
        self.predict = predict
        """The task's model for anticipation (None: this teacher cannot anticipate)."""
        self.step_rewards = step_rewards if noise.criterion is None else None
        """Per-step rewards summing to the default outcome, for the myopic teacher (None: the
        outcome spread evenly over the steps)."""
        if noise.criterion is not None and noise.criterion not in self.criteria:
            known = ", ".join(self.criteria) or "none besides the default"
            raise SoaprlError(f"unknown preference criterion {noise.criterion!r} for this task's "
                              f"teacher; choose from {known}")
        if noise.anticipate and predict is None:
            raise SoaprlError("this task's teacher cannot anticipate (it has no model to predict "
                              "the state with); use a teacher preset without anticipation")
        self.outcome = outcome if noise.criterion is None else self.criteria[noise.criterion]
        self.steps_taught = 0
        self._pending: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._start = np.zeros(0)
        self._step = 0
        self._start_actions: list[np.ndarray] = []
        self._last_start_actions: list[np.ndarray] = []
        self._episode = 0
        self._seen: deque[float] = deque(maxlen=BPREF_WINDOW)

    def start_episode(self, index: int, initial_state: np.ndarray) -> None:
        """Forget what was seen in the previous episode (the delay line restarts)."""
        self._pending.clear()
        self._episode = int(index)
        self._start = np.array(initial_state, dtype=np.float64)
        self._step = 0
        if self._start_actions:
            # How the robot began the episode just ended: the anticipating teacher's
            # expectation of how the next one begins.
            self._last_start_actions = self._start_actions
        self._start_actions = []

    def correction(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The (possibly delayed, missing or flipped) correction for this step."""
        n = self.noise
        action = np.atleast_1d(np.asarray(action, dtype=np.float64))
        self._pending.append((np.array(state, dtype=np.float64), action.copy()))
        t = self.steps_taught
        self.steps_taught += 1
        step = self._step
        self._step += 1
        if n.anticipate and step < n.delay_steps:
            self._start_actions.append(action.copy())
        h = np.zeros(action.shape[0], dtype=np.int8)
        if len(self._pending) > n.delay_steps:
            seen_state, seen_action = self._pending.popleft()
        elif n.anticipate:  # nothing perceived yet: the known start
            seen_state, seen_action = self._start, None
        else:
            return h
        # Draw every random number every step so the stream does not depend on the outcome.
        clock = t if n.decay_per == "step" else self._episode
        give = self.rng.random() < n.feedback_p0 * math.exp(-n.feedback_decay * clock)
        flips = self.rng.random(action.shape[0]) < n.flip_prob
        if not give:
            return h
        if n.anticipate:
            seen_state, seen_action = self._anticipated(seen_state, seen_action, step, action.shape[0])
        diff = np.atleast_1d(self.controller(seen_state)) - seen_action
        h = np.where(np.abs(diff) > n.dead_zone, np.sign(diff), 0.0).astype(np.int8)
        return np.where(flips, -h, h).astype(np.int8)

    def _anticipated(
        self, seen_state: np.ndarray, seen_action: np.ndarray | None, step: int, action_dim: int
    ) -> tuple[np.ndarray, np.ndarray]:
        # (the predicted present state, the action it is judged against): class docstring.
        assert self.predict is not None
        if seen_action is not None:
            return self.predict(seen_state, [seen_action] * self.noise.delay_steps), seen_action
        remembered, zero = self._last_start_actions, np.zeros(action_dim)
        actions = [remembered[k] if k < len(remembered) else zero for k in range(step)]
        expected = remembered[step] if step < len(remembered) else zero
        return self.predict(seen_state, actions), expected

    def preference(self, episode: Episode, previous: Episode) -> int:
        """Compare the true outcomes (B-Pref's ``get_label`` for one pair, in its order).

        1. skip (``skip_eps``): p = 0 when both outcomes are at most the skip threshold;
        2. 'equal' (``equal_eps``, or ``equal_threshold``) decided on the plain outcomes;
        3. the myopic scores (``preference_gamma``): the per-step rewards (the task's
           ``step_rewards``; else the outcome R of a T-step episode spread evenly, R/T per step,
           exact for a +1-per-step outcome) weighted by gamma^(T-1-t);
        4. the label: the higher score (a tie: the previous episode, as B-Pref), or with
           ``preference_beta`` > 0 a Bernoulli draw from sigmoid(beta (S_episode - S_previous));
        5. flipped with ``preference_mistake``; 6. 'equal' overrides the flip (p = 0).

        B-Pref's thresholds are eps x the mean true return of the recent episodes x segment /
        max steps; the segment here is the whole episode, so the factor is the mean outcome of
        the last `BPREF_WINDOW` episodes (this one included). One uniform draw decides the
        mistake for every preference (as before these models), a second the Bernoulli label
        only when ``preference_beta`` > 0, so the oracle and noisy streams are unchanged.
        """
        n = self.noise
        r_new, r_old = float(self.outcome(episode)), float(self.outcome(previous))
        if not self._seen:
            self._seen.append(r_old)
        self._seen.append(r_new)
        mistake = self.rng.random() < n.preference_mistake
        draw = self.rng.random() if n.preference_beta > 0 else 0.0
        margin = float(np.mean(self._seen))
        if n.skip_eps > 0 and max(r_new, r_old) <= n.skip_eps * margin:
            return 0
        diff = r_new - r_old
        equal = abs(diff) <= n.equal_threshold or (n.equal_eps > 0 and abs(diff) < n.equal_eps * margin)
        if n.preference_gamma < 1.0:
            diff = self._myopic(episode, r_new) - self._myopic(previous, r_old)
        if n.preference_beta > 0:
            p = 1 if draw < _sigmoid(n.preference_beta * diff) else -1
        else:
            p = 1 if diff > 0 else -1
        if mistake:
            p = -p
        return 0 if equal else p

    def _myopic(self, episode: Episode, outcome: float) -> float:
        rewards = None
        if self.step_rewards is not None:
            rewards = np.asarray(self.step_rewards(episode), dtype=np.float64)
        if rewards is not None and not (rewards.shape[0] == episode.length and math.isclose(
                float(rewards.sum()), outcome, rel_tol=1e-9, abs_tol=1e-9)):
            rewards = None  # they do not add up to the outcome: spread it evenly instead
        return myopic_score(outcome, episode.length, self.noise.preference_gamma, rewards)

    def green_light(self, episodes: Sequence[Episode]) -> bool:
        """Satisfied with the latest episode, or out of patience."""
        return bool(episodes) and (
            self.satisfied(episodes[-1]) or len(episodes) >= self.noise.max_episodes
        )
