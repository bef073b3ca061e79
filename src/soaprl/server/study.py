"""Study files: what a user study teaches, to whom, under which conditions (strict TOML).

A study file names the tasks (built-in names or task files, relative to the study file),
the conditions participants are assigned to (counterbalanced, recorded), the episode budget,
the instructions, the consent text, the questionnaire (NASA-TLX items and free text) and the
completion code. Unknown keys are refused, so a typo never silently changes a study. See
``docs/studies.md``.
"""

from __future__ import annotations

import hashlib
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.limits import load_toml
from soaprl.neural import check_policy_choice

#: The six NASA-TLX items (Hart & Staveland), on a 21-point scale ("very low" .. "very high";
#: performance: "perfect" .. "failure").
NASA_TLX = (
    ("tlx_mental", "Mental demand: how mentally demanding was the task?"),
    ("tlx_physical", "Physical demand: how physically demanding was the task?"),
    ("tlx_temporal", "Temporal demand: how hurried or rushed was the pace of the task?"),
    ("tlx_performance", "Performance: how successful were you in accomplishing what you were asked "
                        "to do? (1 = perfect, 21 = failure)"),
    ("tlx_effort", "Effort: how hard did you have to work to accomplish your level of performance?"),
    ("tlx_frustration", "Frustration: how insecure, discouraged, irritated, stressed and annoyed "
                        "were you?"),
)


@dataclass(frozen=True)
class StudyTask:
    """One task every participant teaches."""

    ref: str
    """A registered task name or a task file's absolute path."""
    episodes: int
    """Episode budget (the green light comes at the latest after this many)."""
    title: str = ""
    """What the participant's page calls the task (empty: its name in words)."""
    policy: str = "linear"
    """``linear`` (COACH on the task's features) or ``mlp`` (D-COACH, `soaprl.neural`)."""
    neural: dict[str, Any] = field(default_factory=dict)
    """``mlp`` only: the MLP's ``hidden``, ``activation`` and D-COACH's settings."""


@dataclass(frozen=True)
class Condition:
    """One condition of the study."""

    name: str
    """Its name, recorded with every session of the condition."""
    speed: float = 0.5
    """Playback speed (1 = the task's dt in real time)."""
    show_reward: bool = True
    """Show the live SOAP reward r(s) = w . phi(s) in the page."""
    task_order: str = "counterbalanced"
    """``counterbalanced`` (rotated across the participants of the condition) or ``as-listed``."""


@dataclass(frozen=True)
class Question:
    """One questionnaire item."""

    id: str
    """Column name in the answers table and the CSV."""
    text: str
    """What the page asks."""
    kind: str = "scale"
    """``scale`` (1..21, NASA-TLX style) or ``text``."""


@dataclass(frozen=True)
class Recruitment:
    """How a recruiting panel (Prolific, MTurk, SONA) sends participants: ``[recruitment]``."""

    id_params: tuple[str, ...]
    """The query parameter(s) carrying the panel's participant id (the first one present is
    used), e.g. ``PROLIFIC_PID``, ``workerId``, ``id``."""
    completion_url: str = ""
    """Where a participant goes after the questionnaire (the panel's completion link)."""


#: What a panel's participant id may look like (Prolific: 24 hex digits; MTurk: letters and
#: digits; SONA: digits); anything else is refused at ``/join``.
PANEL_ID_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_.@:")
PANEL_ID_MAX = 64


@dataclass(frozen=True)
class Study:
    """A parsed study file."""

    name: str
    """Short name: the store's and the sessions' folder name."""
    title: str
    """Shown at the top of every page."""
    tasks: tuple[StudyTask, ...]
    """What each participant teaches."""
    conditions: tuple[Condition, ...]
    """Assigned round-robin in order of joining (counterbalanced)."""
    participants: int
    """How many participant links the server makes."""
    instructions: str = ""
    """The instructions page (plain text; blank lines split paragraphs)."""
    consent: str = ""
    """The consent text; the participant must agree before anything is recorded."""
    questions: tuple[Question, ...] = ()
    """The questionnaire at the end."""
    completion_code: str = ""
    """Shown when everything is done (to claim payment on a recruiting platform)."""
    source: str = ""
    """The study file's path."""
    source_hash: str = ""
    """SHA-256 of the file's bytes (recorded with every session)."""
    raw: dict[str, Any] = field(default_factory=dict, compare=False)
    """The parsed TOML, recorded in the store."""
    keys: dict[str, Any] = field(default_factory=dict)
    """Key rebindings, the keyboard window's ``[keys]`` table (action -> key name(s))."""
    recruitment: Recruitment | None = None
    """The ``[recruitment]`` table (panel id parameter, completion URL), if any."""

    def keymap(self) -> Any:
        """The study's `KeyMap` (defaults with ``[keys]`` applied)."""
        from soaprl.teachers.keys import KeyMap

        return KeyMap.from_names(self.keys, source=f"{self.source} [keys]")

    def assign(self, position: int) -> tuple[Condition, tuple[StudyTask, ...]]:
        """The condition and task order of the ``position``-th participant (from 0).

        Conditions go round-robin; within a condition, a counterbalanced task order rotates
        by one task per participant of that condition (a Latin square over the tasks).
        """
        condition = self.conditions[position % len(self.conditions)]
        tasks = self.tasks
        if condition.task_order == "counterbalanced" and len(tasks) > 1:
            shift = (position // len(self.conditions)) % len(tasks)
            tasks = tasks[shift:] + tasks[:shift]
        return condition, tasks

    def condition(self, name: str) -> Condition:
        """The condition called ``name``."""
        for c in self.conditions:
            if c.name == name:
                return c
        raise SoaprlError(f"study {self.name}: no condition {name!r}")


_TOP = {"study", "task", "condition", "question", "keys", "recruitment"}
_RECRUITMENT = {"id_param", "completion_url"}
_STUDY = {"name", "title", "participants", "instructions", "consent", "completion_code", "nasa_tlx"}
_TASK = {"name", "episodes", "title", "policy", "neural"}
#: Bounds of a study file's numbers: links are made (and stored) one per participant up front,
#: and every episode is a session row; a study beyond these is a typo, not a study.
MAX_PARTICIPANTS = 100_000
MAX_EPISODES = 10_000
_CONDITION = {"name", "speed", "show_reward", "task_order"}
_QUESTION = {"id", "text", "kind"}


def _check_keys(where: str, table: Any, allowed: set[str]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise SoaprlError(f"{where}: expected a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SoaprlError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
    return table


def _typed(where: str, value: Any, kind: type | tuple[type, ...], what: str) -> Any:
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise SoaprlError(f"{where}: {what} must be {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


def _recruitment(where: str, table: Any) -> Recruitment:
    from urllib.parse import urlsplit

    _check_keys(where, table, _RECRUITMENT)
    params = table.get("id_param")
    params = [params] if isinstance(params, str) else params
    if (not isinstance(params, list) or not params
            or not all(isinstance(p, str) and p and len(p) <= 64 and p.isascii()
                       and all(ch.isalnum() or ch in "-_." for ch in p) for p in params)):
        raise SoaprlError(f"{where}: id_param must be a query parameter name (letters, digits, "
                          f"- _ .) or a list of them, e.g. \"PROLIFIC_PID\"; got {params!r}")
    url = _typed(where, table.get("completion_url", ""), str, "completion_url")
    if url:
        parts = urlsplit(url)
        if (parts.scheme not in ("http", "https") or not parts.netloc or len(url) > 2000
                or any(ch.isspace() or ord(ch) < 32 for ch in url)):
            raise SoaprlError(f"{where}: completion_url must be an http(s) URL, got {url!r}")
    return Recruitment(id_params=tuple(params), completion_url=url)


def load_study(path: str | Path) -> Study:
    """Read and check a study file; a one-line [`SoaprlError`][soaprl.errors.SoaprlError] for anything
    wrong."""
    path = Path(path)
    if not path.is_file():
        raise SoaprlError(f"{path}: no such study file")
    data = path.read_bytes()
    try:
        raw = load_toml(data.decode("utf-8"), str(path))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise SoaprlError(f"{path}: not a valid TOML file: {exc}") from None
    _check_keys(str(path), raw, _TOP)
    st = _check_keys(f"{path} [study]", raw.get("study", {}), _STUDY)
    name = _typed(f"{path} [study]", st.get("name", ""), str, "name")
    if not name or not all(ch.isalnum() or ch in "-_" for ch in name):
        raise SoaprlError(f"{path} [study]: name must be letters, digits, - or _, got {name!r}")
    participants = _typed(f"{path} [study]", st.get("participants", 1), int, "participants")
    if not 1 <= participants <= MAX_PARTICIPANTS:
        raise SoaprlError(f"{path} [study]: participants must be in 1..{MAX_PARTICIPANTS}, got "
                          f"{participants}")
    tasks = []
    for i, t in enumerate(raw.get("task", [])):
        where = f"{path} [[task]] #{i + 1}"
        _check_keys(where, t, _TASK)
        ref = _typed(where, t.get("name", ""), str, "name")
        if ref.endswith(".toml"):
            ref = str((path.parent / ref).resolve())
        from soaprl.task import get_task

        task_name = get_task(ref).name  # an unknown task fails now, not at the first participant
        episodes = _typed(where, t.get("episodes", 20), int, "episodes")
        if not 1 <= episodes <= MAX_EPISODES:
            raise SoaprlError(f"{where}: episodes must be in 1..{MAX_EPISODES}, got {episodes}")
        title = _typed(where, t.get("title", ""), str, "title")
        if len(title) > 200:
            raise SoaprlError(f"{where}: title must be at most 200 characters")
        # A session file is named by the task's name: two tasks of one name (a file and the
        # built-in, two files) would share it, and the second would never be taught.
        for j, earlier in enumerate(tasks):
            if get_task(earlier.ref).name == task_name:
                raise SoaprlError(f"{where}: task {task_name!r} is already listed (#{j + 1}); each "
                                  "task of a study needs its own name")
        policy = t.get("policy", "linear")
        try:
            neural = check_policy_choice(policy, t.get("neural"))
        except SoaprlError as exc:
            raise SoaprlError(f"{where}: {exc}") from None
        tasks.append(StudyTask(ref=ref, episodes=episodes, title=title, policy=policy,
                               neural=neural))
    if not tasks:
        raise SoaprlError(f"{path}: a study needs at least one [[task]]")
    conditions = []
    for i, c in enumerate(raw.get("condition", [{"name": "default"}])):
        where = f"{path} [[condition]] #{i + 1}"
        _check_keys(where, c, _CONDITION)
        cname = _typed(where, c.get("name", ""), str, "name")
        speed = float(_typed(where, c.get("speed", 0.5), (int, float), "speed"))
        if not 0 < speed <= 4:
            raise SoaprlError(f"{where}: speed must be in (0, 4], got {speed}")
        order = _typed(where, c.get("task_order", "counterbalanced"), str, "task_order")
        if order not in ("counterbalanced", "as-listed"):
            raise SoaprlError(f"{where}: task_order must be counterbalanced or as-listed")
        conditions.append(Condition(name=cname, speed=speed,
                                    show_reward=_typed(where, c.get("show_reward", True), bool,
                                                       "show_reward"),
                                    task_order=order))
    if not conditions or len({c.name for c in conditions}) != len(conditions) or not all(
            c.name for c in conditions):
        raise SoaprlError(f"{path}: conditions need distinct, non-empty names")
    questions = []
    if _typed(f"{path} [study]", st.get("nasa_tlx", False), bool, "nasa_tlx"):
        questions += [Question(id=qid, text=text) for qid, text in NASA_TLX]
    for i, q in enumerate(raw.get("question", [])):
        where = f"{path} [[question]] #{i + 1}"
        _check_keys(where, q, _QUESTION)
        qid = _typed(where, q.get("id", ""), str, "id")
        kind = _typed(where, q.get("kind", "text"), str, "kind")
        if kind not in ("scale", "text"):
            raise SoaprlError(f"{where}: kind must be scale or text")
        questions.append(Question(id=qid, text=_typed(where, q.get("text", ""), str, "text"), kind=kind))
    if len({q.id for q in questions}) != len(questions) or not all(q.id for q in questions):
        raise SoaprlError(f"{path}: questions need distinct, non-empty ids")
    keys = raw.get("keys", {})
    if not isinstance(keys, dict):
        raise SoaprlError(f"{path} [keys]: expected a table")
    study = Study(
        name=name,
        title=_typed(f"{path} [study]", st.get("title", name), str, "title"),
        tasks=tuple(tasks),
        conditions=tuple(conditions),
        participants=participants,
        instructions=_typed(f"{path} [study]", st.get("instructions", ""), str, "instructions"),
        consent=_typed(f"{path} [study]", st.get("consent", ""), str, "consent"),
        questions=tuple(questions),
        completion_code=_typed(f"{path} [study]", st.get("completion_code", ""), str,
                               "completion_code"),
        source=str(path.resolve()),
        source_hash=hashlib.sha256(data).hexdigest(),
        raw=raw,
        keys=keys,
        recruitment=(_recruitment(f"{path} [recruitment]", raw["recruitment"])
                     if "recruitment" in raw else None),
    )
    study.keymap()  # a bad binding fails now, in one line
    return study
