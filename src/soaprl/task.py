"""Tasks: what teaching, reward learning and RL need to know about one environment.

A [`Task`][soaprl.task.Task] bundles an env factory, the policy's and the reward's features, the simulated
teacher, the success test, the transfer scenarios and, optionally, a compiled rollout, an
engineered reference reward and a keyboard view. Commands and library calls take a task
name, a task file path or a ``Task`` object; nothing in the core knows a particular task.

Tasks are found through one registry. [`register_task`][soaprl.task.register_task] adds a factory under a
name; an installed package can do the same through the entry-point group ``soaprl.tasks`` (the
built-in ``cartpole`` and ``visual-servo`` tasks are registered exactly that way, in
soaprl's own ``pyproject.toml``)::

    [project.entry-points."soaprl.tasks"]
    my-robot = "my_package.soaprl_task:make_task"

A factory is a no-argument callable returning a [`Task`][soaprl.task.Task]; it is called on first use.
"""

from __future__ import annotations

import hashlib
import importlib
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.teachers.base import Teacher, TeacherNoise
from soaprl.trajectory import Episode

if TYPE_CHECKING:
    from soaprl.rl.rollout import Rollout

#: Entry-point group through which installed packages register tasks.
ENTRY_POINT_GROUP = "soaprl.tasks"
#: What loads a task file (``module:function(Path) -> Task``).
TASK_FILE_LOADER = "soaprl.taskfile:load_task_file"

StateReward = Callable[[np.ndarray], np.ndarray]
"""A reward of states, batched: (n, state_size) -> (n,)."""


@dataclass(frozen=True)
class Scenario:
    """A named situation to train in: env options (start state, masses, locked joints...)."""

    name: str
    """Name used on the command line and in results."""
    description: str
    """One line for listings and reports."""
    env_options: Mapping[str, Any] = field(default_factory=dict)
    """Options of [`Task.make_env`][soaprl.task.Task.make_env] (and of the task's rollout) for this
    scenario."""
    reuse: bool = True
    """Whether a taught policy can start RL here (False when the action space changes)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (recorded with every result)."""
        return {
            "name": self.name,
            "description": self.description,
            "env_options": _jsonable(self.env_options),
            "reuse": self.reuse,
        }


@dataclass(frozen=True)
class ReferenceReward:
    """A task's engineered reward over states and the state distribution EPIC compares over."""

    reward: StateReward
    """The engineered reward, batched over states."""
    states: Callable[[np.random.Generator, int], np.ndarray]
    """Draw n states of the documented distribution."""
    description: str
    """One line for reports."""
    terminal: Callable[[np.ndarray], np.ndarray] | None = None
    """Which states end an episode (batched, -> bool), if the task can say: there a reward
    with an absorbing end pays its absorbing weight (EPIC); None: no state is terminal."""


RolloutFactory = Callable[..., "Rollout"]
"""``make_rollout(env_options, reward=None, max_steps=None) -> Rollout`` (see `soaprl.rl.rollout`)."""


@dataclass(frozen=True)
class Task:
    """What is needed to teach, learn a reward for, and train on one task."""

    name: str
    """Name used on the command line and in artifacts."""
    dt: float
    """Seconds per step (rescales the teacher's reaction delay and credit assignment)."""
    action_dim: int
    """Action dimensions of the teaching env (one correction per dimension)."""
    policy_features: Callable[[], RBFSpec]
    """Features f(s) of the policy and the human-feedback model."""
    reward_features: Callable[[], RBFSpec]
    """Features phi(s) of the learned reward."""
    make_env: Callable[..., gym.Env]
    """Build the env; keyword options are task-specific (init_state, masses, joints...)."""
    make_teacher: Callable[[TeacherNoise, np.random.Generator, gym.Env], Teacher]
    """The simulated reference teacher for an env of this task."""
    solved: Callable[[Episode], bool]
    """True when an episode shows the task done (the simulated teacher's green light)."""
    default_env_options: Mapping[str, Any] = field(default_factory=dict)
    """Options of the teaching env used when none are given."""
    episode_extras: Callable[[Episode], dict[str, float]] | None = None
    """Task scalars recorded with each taught episode (e.g. mean tracking error)."""
    scenarios: Mapping[str, Scenario] = field(default_factory=dict)
    """Transfer scenarios by name; the first is the default of ``train``."""
    make_rollout: RolloutFactory | None = None
    """A compiled rollout where the task has its own fast physics; None: the generic one."""
    reference_reward: ReferenceReward | None = None
    """The engineered reward, if the task has one (EPIC distances, reports)."""
    keyboard_view: Callable[[gym.Env], Any] | None = None
    """A custom picture for the keyboard window; None shows the env's ``rgb_array`` frame."""
    keys: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    """Keyboard correction keys: action name -> (action dimension, sign)."""
    configs: Path | None = None
    """Folder of the task's built-in experiment configs (``*.toml``), if any."""
    report: Callable[..., dict[str, Any]] | None = None
    """The task's own analysis of its studies: ``report(results, out, *, seconds, backend,
    figures, stats, quick) -> summary`` writes figures, report.md and summary.json from the
    sweep's results (None: the generic report of `soaprl.experiments.report`)."""
    max_steps: int | None = None
    """Step cap of an episode (None: the env's own)."""
    search_defaults: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Policy-search settings tuned for this task, by method (``power``, ``cem``)."""
    roll_out_start: bool = False
    """RL's first episode rolls out the start policy unperturbed (see `soaprl.rl.loop`)."""
    train_batch: Callable[..., list[Any]] | None = None
    """Many runs at once: ``train_batch(pairs) -> list[RunResult]`` for ``pairs`` of
    (TrainConfig, run index) of this task (any scenarios, rewards, budgets), equal to
    ``[run_training(c, i) for c, i in pairs]`` up to round-off (the cart-pole multiplexes runs
    onto SIMD lanes); None: one run at a time."""
    source: str | None = None
    """Where the task came from: ``builtin:NAME``, a task file's path, ``python``."""
    source_hash: str | None = None
    """SHA-256 of the task file, so sessions and rewards of an edited task are refused."""
    absorbing: bool = False
    """Learned rewards get an absorbing end of episode (`soaprl.objectives.absorbing`):
    an early-ended episode is padded to ``max_steps`` with an absorbing state of its own
    learned weight. False is the paper's reward (the built-in tasks' default)."""
    soap_update: str = "paper"
    """SOAP's step per comparison: ``paper`` (eq. 5) or ``bounded`` (see docs/objectives.md)."""
    soap_green_light: bool = False
    """SOAP also learns from the green light: the approved episode beats every earlier one."""
    outcome_text: Callable[[Episode], str] | None = None
    """How an episode ended, in plain words for the person who taught it (the study page's
    prompt: "The pole fell after 35 steps."); None: `outcome_text`'s default from the length
    and whether the episode ended early."""
    coach: Mapping[str, Any] = field(default_factory=dict)
    """COACH's settings for this task (`soaprl.coach.CoachConfig` fields: ``step_rule``,
    ``error_magnitude``, ``beta``); empty: CoachConfig's defaults (the paper's plain step,
    e = 5, the built-in tasks' setting). A task file's default is the normalized step
    (`soaprl.coach.TASK_FILE_COACH`)."""
    alone_seeds: tuple[int, ...] = ()
    """Reset seeds (besides the task's own start) from which `soaprl.teaching.check_alone` rolls
    the taught policy out without its teacher."""
    green_light_alone: bool = False
    """The simulated teacher's green light counts only when the policy also does the task
    alone from every start of `soaprl.teaching.check_alone` (else teaching goes on)."""

    def scenario(self, name: str | None = None) -> Scenario:
        """The scenario called ``name`` (default: the first), or a one-line error."""
        if not self.scenarios:
            nominal = Scenario("nominal", "the teaching env", dict(self.default_env_options))
            if name in (None, "nominal"):
                return nominal
            raise SoaprlError(f"task {self.name} has no scenario {name!r}; it has only nominal")
        if name is None:
            return next(iter(self.scenarios.values()))
        if name not in self.scenarios:
            raise SoaprlError(f"unknown scenario {name!r} for {self.name}; choose from "
                              f"{', '.join(self.scenarios)}")
        return self.scenarios[name]

    def identity(self) -> dict[str, Any]:
        """What artifacts record about the task: its name and, for a task file, its hash."""
        return {"task": self.name, "task_hash": self.source_hash}

    def check_identity(self, recorded: Mapping[str, Any], what: str) -> None:
        """Refuse an artifact of another task, or of an edited task file."""
        task = recorded.get("task")
        if task != self.name:
            raise SoaprlError(f"{what} is for task {task!r}, not {self.name!r}")
        stored = recorded.get("task_hash")
        if self.source_hash is not None and stored is not None and stored != self.source_hash:
            raise SoaprlError(f"{what} was made with another version of the task file "
                              f"{self.source} (hash {str(stored)[:10]} != {self.source_hash[:10]})")


def outcome_text(task: Task, episode: Episode) -> str:
    """How ``episode`` ended, in plain words: the task's own `Task.outcome_text`, else the
    default ("The episode ended early, after 35 steps." / "The episode ran its full length
    (500 steps).")."""
    if task.outcome_text is not None:
        return str(task.outcome_text(episode))
    return default_outcome_text(episode)


def default_outcome_text(episode: Episode) -> str:
    """The outcome of an episode from whether it ended early and its length."""
    steps = episode.length
    unit = "step" if steps == 1 else "steps"
    if episode.terminated:
        return f"The episode ended early, after {steps} {unit}."
    return f"The episode ran its full length ({steps} {unit})."


#: Fields an ``[outcome]`` template of a task file may name.
OUTCOME_FIELDS = ("steps", "corrections", "return")


def outcome_templates(table: Mapping[str, Any]) -> Callable[[Episode], str]:
    """A task file's ``[outcome]`` table (``ended``: an episode that ended early, ``full``: one
    that ran to its cap; each a template naming {steps}, {corrections}, {return}) as a
    `Task.outcome_text` hook; refuses unknown keys and fields in one line."""
    import string

    if not isinstance(table, Mapping):
        raise SoaprlError("outcome: expected a table with ended and full templates")
    unknown = sorted(set(table) - {"ended", "full"})
    if unknown:
        raise SoaprlError(f"outcome: unknown key {unknown[0]!r}; allowed: ended, full")
    for key, text in table.items():
        if not isinstance(text, str) or not text.strip() or len(text) > 300:
            raise SoaprlError(f"outcome.{key}: expected a short text (at most 300 characters)")
        try:
            names = [f for _, f, _, _ in string.Formatter().parse(text) if f is not None]
        except ValueError as exc:
            raise SoaprlError(f"outcome.{key}: not a template ({exc})") from None
        bad = [n for n in names if n not in OUTCOME_FIELDS]
        if bad:
            raise SoaprlError(f"outcome.{key}: unknown field {{{bad[0]}}}; a template may name "
                              + ", ".join("{" + f + "}" for f in OUTCOME_FIELDS))
    templates = dict(table)

    def text(episode: Episode) -> str:
        template = templates.get("ended" if episode.terminated else "full")
        if template is None:
            return default_outcome_text(episode)
        return template.format(steps=episode.length, corrections=episode.n_corrections,
                               **{"return": f"{episode.baseline_return:.4g}"})

    return text


TaskFactory = Callable[[], Task]
TaskLike = str | Path | Task

_FACTORIES: dict[str, TaskFactory] = {}
_CACHE: dict[str, Task] = {}
_ENTRY_POINTS_LOADED = False
#: Task files a job from another host brought along: the path its payload names -> the copy
#: here (set by `task_file_copies` while the job runs).
_COPIES: dict[str, Path] = {}


@contextmanager
def task_file_copies(copies: Mapping[str, Path]) -> Iterator[None]:
    """While inside, [`get_task`][soaprl.task.get_task] of a path in ``copies`` loads the copy instead.

    A job run on another host names its task file by the driver's path (which is in its key
    and in what it records); the bytes came with the job (`soaprl.experiments.travel`).
    """
    _COPIES.update({str(k): Path(v) for k, v in copies.items()})
    try:
        yield
    finally:
        for k in copies:
            _COPIES.pop(str(k), None)


def register_task(name: str, factory: TaskFactory, *, replace: bool = False) -> None:
    """Register a task factory under ``name`` (what ``soaprl teach NAME`` looks up)."""
    if not isinstance(name, str) or not name or "/" in name or name.endswith(".toml"):
        raise SoaprlError(f"a task name must be a non-empty string without '/', got {name!r}")
    if not callable(factory):
        raise SoaprlError(f"the factory of task {name!r} is not callable")
    _load_entry_points()
    if name in _FACTORIES and not replace:
        raise SoaprlError(f"task {name!r} is already registered (pass replace=True)")
    _FACTORIES[name] = factory
    _CACHE.pop(name, None)


def _load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    from importlib.metadata import entry_points

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _FACTORIES:
            _FACTORIES[ep.name] = _lazy(ep)


def _lazy(ep: Any) -> TaskFactory:
    def factory() -> Task:
        try:
            made = ep.load()
        except Exception as exc:  # an installed plugin that fails to import
            raise SoaprlError(f"task {ep.name!r} ({ep.value}) failed to load: {exc}") from None
        return made()

    return factory


def task_names() -> tuple[str, ...]:
    """Names of the registered tasks (built-in, entry points, and
    [`register_task`][soaprl.task.register_task])."""
    _load_entry_points()
    return tuple(_FACTORIES)


def get_task(task: TaskLike) -> Task:
    """A task by registered name, by task-file path (``*.toml``), or the given ``Task`` itself."""
    if isinstance(task, Task):
        return task
    text = str(task)
    if isinstance(task, Path) or text.endswith(".toml") or "/" in text:
        # Looked up by name, like the learners' registry: soaprl.taskfile builds Tasks, so a
        # direct import here would be an import cycle.
        module, _, attr = TASK_FILE_LOADER.partition(":")
        return getattr(importlib.import_module(module), attr)(_COPIES.get(text, Path(text)))
    _load_entry_points()
    if text not in _FACTORIES:
        raise SoaprlError(f"unknown task {text!r}; choose from {', '.join(_FACTORIES)} "
                          "or give a task file (*.toml)")
    if text not in _CACHE:
        made = _FACTORIES[text]()
        if not isinstance(made, Task):
            raise SoaprlError(f"the factory of task {text!r} returned {type(made).__name__}, "
                              "not a soaprl.Task")
        if made.name != text:
            raise SoaprlError(f"the factory registered as {text!r} made a task named {made.name!r}")
        _CACHE[text] = made
    return _CACHE[text]


def file_hash(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, tuple | list | np.ndarray):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
