"""Experiment configs (TOML), parsed strictly: an unknown key is an error, not a silent default."""

from __future__ import annotations

import tomllib
import typing
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.limits import load_toml

#: The paper's rewards: SOAP (online), REIRL, REIRLp and the task's own (baseline).
PAPER_REWARDS = ("soap", "reirl", "reirlp", "baseline")
#: soaprl's variants beside them (issue 17), learned in the teaching stage from the very same
#: sessions (`soaprl.experiments.jobs.VARIANT_LEARNERS`): Bradley-Terry with the green
#: light's pairs, and each learned reward with an absorbing end of episode (``-abs``).
VARIANT_REWARDS = ("bt", "soap-abs", "reirl-abs", "reirlp-abs", "bt-abs")
#: REIRL / REIRLp as Boularias et al. construct them (`soaprl.objectives.reirl_boularias`,
#: issue 26), beside the paper's construction: learned in the teaching stage as the variants are.
BOULARIAS_REWARDS = ("reirl-boularias", "reirlp-boularias")
#: Every reward a curve can name.
REWARDS = (*PAPER_REWARDS, *VARIANT_REWARDS, *BOULARIAS_REWARDS)
#: Names of the curves in legends and tables.
REWARD_LABELS = {"soap": "SOAP", "reirl": "REIRL", "reirlp": "REIRLp", "baseline": "Baseline",
                 "bt": "BT", "soap-abs": "SOAP-abs", "reirl-abs": "REIRL-abs", "reirlp-abs": "REIRLp-abs",
                 "bt-abs": "BT-abs", "reirl-boularias": "REIRL (Boularias)",
                 "reirlp-boularias": "REIRLp (Boularias)"}


@dataclass(frozen=True)
class TeachingStage:
    """The teaching stage: chained SOAP runs per teacher seed."""

    teacher: str = "noisy"
    """Simulated teacher preset."""
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)
    """Teacher seeds; each curve's runs are spread evenly over them."""
    max_episodes: tuple[int, ...] = (40, 60)
    """Episode budget of each chained run (w of one run starts the next)."""
    init_states: tuple[tuple[float, ...], ...] = ()
    """Start state of each chained run (``init_state`` env option); empty: the env's own."""
    env_options: dict[str, Any] = field(default_factory=dict)
    """Teaching env options shared by every run (task defaults fill the rest)."""
    run_seeds: str = "same"
    """``same``: every run of teacher seed s is taught with seed s; ``distinct``: run k with
    n s + k (n runs), for tasks whose runs start alike and would otherwise replay each other."""
    learners: dict[str, Any] = field(default_factory=dict)
    """Options of the batch learners by name (reirl, reirlp, bt), e.g. ``{reirl = {eps_scale = 1.0}}``;
    a variant curve's learner (``reirl-abs``) takes its base learner's options too."""
    criterion: str | None = None
    """What the simulated teacher's preferences compare (the task teacher's criteria, e.g. the
    cart-pole's ``steps`` or ``steady``); None: the teacher's default."""

    def teach_options(self) -> dict[str, Any]:
        """The `TeachConfig` options of every run beyond seed, budget and
        env (empty by default, so the teaching jobs' keys stay those of the default teacher)."""
        return {} if self.criterion is None else {"criterion": self.criterion}

    def runs(self, seed: int) -> list[dict[str, Any]]:
        """The chained runs of teacher seed ``seed``: seed, budget and env options of each."""
        n = len(self.max_episodes)
        out = []
        for k, budget in enumerate(self.max_episodes):
            options = dict(self.env_options)
            if self.init_states:
                options["init_state"] = tuple(float(v) for v in self.init_states[k])
            run_seed = seed if self.run_seeds == "same" else n * seed + k
            out.append({"seed": run_seed, "max_episodes": int(budget), "env_options": options})
        return out


@dataclass(frozen=True)
class RLStage:
    """The RL stage: policy search runs per curve."""

    runs: int = 50
    """Runs per curve."""
    episodes: int = 1000
    """Episodes per run."""
    method: str = "power"
    """Policy search method."""
    eval_every: int = 50
    """Evaluate the mean policy without exploration every this many episodes."""
    seed: int = 0
    """Root seed of the RL runs."""
    search: dict[str, Any] = field(default_factory=dict)
    """Overrides of the search method's settings (after the task's own)."""
    roll_out_start: bool | None = None
    """Roll the start out unperturbed as each run's first episode (None: on for reuse curves,
    else the task's default)."""
    reuse_exploration: float | None = None
    """Reuse curves: initial exploration relative to scratch (None: the default,
    `soaprl.rl.training.REUSE_EXPLORATION`)."""
    rollout_options: dict[str, Any] = field(default_factory=dict)
    """Keyword options of the task's rollout (e.g. the arm's ``policy`` parameterization)."""


@dataclass(frozen=True)
class Curve:
    """One learning curve: a reward on a scenario, from scratch or from the taught policy."""

    reward: str
    """soap, reirl, reirlp or baseline (the paper's), or one of soaprl's variants
    (`VARIANT_REWARDS`)."""
    scenario: str = "nominal"
    """Transfer scenario name."""
    reuse: bool = False
    """Start the search from the taught policy (dashed in the figures)."""

    @property
    def label(self) -> str:
        """Legend name."""
        return REWARD_LABELS[self.reward] + (" (reuse)" if self.reuse else "")

    @property
    def key(self) -> str:
        """Short stable identifier."""
        return f"{self.reward}-{self.scenario}" + ("-reuse" if self.reuse else "")


@dataclass(frozen=True)
class Claim:
    """A qualitative claim of the paper, checked from the measured curves."""

    text: str
    """The claim as the paper words it."""
    check: str
    """Name of the check in `soaprl.experiments.claims`."""
    args: dict[str, Any] = field(default_factory=dict)
    """Arguments of the check."""
    measure: str = "final"
    """The measure the claim's words point to (`soaprl.experiments.claims.MEASURES`):
    ``final`` for an outcome, ``auc``/``auc100``/``auc250`` for progress or speed over the
    run or its start, ``to_cap`` for episodes until the cap. Reports show every measure and
    mark this one."""
    paper: str = ""
    """Identifier of the paper's own claim this checks: soaprl may split one sentence into
    several checks (one per curve) that share it. Empty: a claim of its own."""


@dataclass(frozen=True)
class ExperimentConfig:
    """One figure's experiment."""

    name: str
    """Identifier (fig2, fig3a, ...)."""
    task: str
    """Task name."""
    figure: str
    """Paper figure number."""
    title: str
    """Figure title."""
    teaching: TeachingStage
    """How the rewards and taught policies are obtained."""
    rl: RLStage
    """How each curve's runs are trained."""
    curves: tuple[Curve, ...]
    """The curves of the figure."""
    claims: tuple[Claim, ...] = ()
    """The paper's claims about this figure."""
    study: dict[str, Any] = field(default_factory=dict)
    """Options of the task's own analysis ([`soaprl.task.Task.report`][soaprl.task.Task.report]), if it has
    one."""
    variant_of: str = ""
    """The paper figure this experiment is a soaprl variant of (e.g. Fig. 2 from run 1's
    start); its claims are then soaprl's added variants, counted apart from the paper's."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def _strict(cls: type, data: Any, where: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise SoaprlError(f"{where}: expected a table, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise SoaprlError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(sorted(known))})")
    return data


def _tuple(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_tuple(v) for v in value)
    return value


def _build(cls: type, data: Any, where: str) -> Any:
    data = {k: _tuple(v) for k, v in _strict(cls, data, where).items()}
    hints = typing.get_type_hints(cls)
    for key, value in data.items():
        if not _fits(value, hints.get(key, Any)):
            raise SoaprlError(f"{where}: {key} must be {_describe(hints[key])}, got {value!r}")
    try:
        return cls(**data)
    except TypeError as exc:
        raise SoaprlError(f"{where}: {exc}") from None


def _fits(value: Any, hint: Any) -> bool:
    """Whether a TOML value has the type a config field declares (``runs = "many"`` has not)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if origin is dict or hint is dict:
        return isinstance(value, dict)
    if origin is tuple:
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_fits(v, args[0]) for v in value)
        return not args or (len(args) == len(value) and all(_fits(v, a) for v, a in zip(value, args,
                                                                                          strict=True)))
    return True  # a type this check does not know: the dataclass and validate() decide


def _describe(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        return f"a list of {_describe(args[0])}s" if args else "a list"
    if origin is dict or hint is dict:
        return "a table"
    names = {int: "a whole number", float: "a number", str: "a string", bool: "true or false"}
    return names.get(hint, str(hint))


def _bad_study(source: str) -> dict[str, Any]:
    raise SoaprlError(f"{source}: [study] must be a table")


def parse_config(data: dict[str, Any], source: str = "config") -> ExperimentConfig:
    """Validate a parsed TOML document into an `ExperimentConfig`."""
    from soaprl.task import get_task

    top = _strict(ExperimentConfig, {k: v for k, v in data.items()}, source)
    for key in ("name", "task", "figure", "title", "curves"):
        if key not in top:
            raise SoaprlError(f"{source}: missing key {key!r}")
    get_task(str(top["task"]))
    teaching = _build(TeachingStage, top.get("teaching", {}), f"{source} [teaching]")
    rl = _build(RLStage, top.get("rl", {}), f"{source} [rl]")
    if not isinstance(top["curves"], list):
        raise SoaprlError(f"{source}: [[curves]] must be a list of curves")
    curves = tuple(_build(Curve, c, f"{source} [[curves]] #{i + 1}")
                   for i, c in enumerate(top.get("curves", [])))
    claims = tuple(
        _build(Claim, c, f"{source} [[claims]] #{i + 1}") for i, c in enumerate(top.get("claims", []))
    )
    config = ExperimentConfig(
        name=str(top["name"]), task=str(top["task"]), figure=str(top["figure"]),
        title=str(top["title"]), teaching=teaching, rl=rl, curves=curves, claims=claims,
        study=dict(top.get("study", {})) if isinstance(top.get("study", {}), dict) else _bad_study(source),
        variant_of=str(top.get("variant_of", "")),
    )
    validate(config, source)
    return config


def validate(config: ExperimentConfig, source: str) -> None:
    """Check names and ranges that the dataclasses cannot."""
    from soaprl.task import get_task
    from soaprl.teachers.base import PRESETS

    if config.teaching.teacher not in PRESETS:
        raise SoaprlError(f"{source}: unknown teacher {config.teaching.teacher!r}")
    if not config.teaching.seeds:
        raise SoaprlError(f"{source}: [teaching] seeds must not be empty")
    if config.teaching.init_states and len(config.teaching.init_states) != len(config.teaching.max_episodes):
        raise SoaprlError(f"{source}: [teaching] init_states and max_episodes differ in length")
    if config.teaching.run_seeds not in ("same", "distinct"):
        raise SoaprlError(f"{source}: [teaching] run_seeds must be 'same' or 'distinct'")
    if config.teaching.criterion is not None:
        _check_criterion(config, source)
    known = ("reirl", "reirlp", "bt", "reirl-boularias", "reirlp-boularias")
    unknown = sorted(set(config.teaching.learners) - set(known))
    if unknown:
        raise SoaprlError(f"{source}: [teaching.learners] unknown learner {unknown[0]!r} "
                          f"({', '.join(known)})")
    if config.rl.runs < 1 or config.rl.episodes < 1 or config.rl.eval_every < 1:
        raise SoaprlError(f"{source}: [rl] runs, episodes and eval_every must be >= 1")
    from soaprl.limits import MAX_EPISODES, MAX_RUNS, check_int

    check_int(config.rl.runs, f"{source}: [rl] runs", high=MAX_RUNS)
    check_int(config.rl.episodes, f"{source}: [rl] episodes", high=MAX_EPISODES)
    task = get_task(config.task)
    names = tuple(task.scenarios) or ("nominal",)
    for curve in config.curves:
        if curve.scenario in names and curve.reuse and not task.scenario(curve.scenario).reuse:
            raise SoaprlError(f"{source}: scenario {curve.scenario!r} cannot reuse the taught policy")
        if curve.reward not in REWARDS:
            raise SoaprlError(f"{source}: unknown reward {curve.reward!r}; choose from {', '.join(REWARDS)}")
        if names is not None and curve.scenario not in names:
            choices = ", ".join(names)
            raise SoaprlError(f"{source}: unknown scenario {curve.scenario!r}; choose from {choices}")
    from soaprl.experiments.claims import CHECKS, MEASURES

    for claim in config.claims:
        if claim.check not in CHECKS:
            raise SoaprlError(f"{source}: unknown claim check {claim.check!r}")
        _check_claim_args(config, claim, CHECKS[claim.check], source)
        if claim.measure not in MEASURES:
            raise SoaprlError(f"{source}: unknown claim measure {claim.measure!r}; choose from "
                              f"{', '.join(MEASURES)}")


def _check_claim_args(config: ExperimentConfig, claim: Claim, check: Any, source: str) -> None:
    """A claim's arguments fit its check and name curves of the config: found now, not
    after the whole study has run."""
    import inspect

    try:
        inspect.signature(check).bind({}, **claim.args)
    except TypeError as exc:
        raise SoaprlError(f"{source}: claim {claim.check!r}: bad arguments ({exc})") from None
    curves = {c.reward + ("-reuse" if c.reuse else "") for c in config.curves}
    for key in ("a", "b"):
        named = claim.args.get(key)
        for name in (named if isinstance(named, list) else [named] if named is not None else []):
            if name not in curves:
                raise SoaprlError(f"{source}: claim {claim.check!r} names curve {name!r}, which the "
                                  f"config does not have; its curves: {', '.join(sorted(curves))}")


def _check_criterion(config: ExperimentConfig, source: str) -> None:
    # The task's own teacher knows its criteria: build it once, as teaching will.
    import numpy as np

    from soaprl.task import get_task
    from soaprl.teachers.base import preset

    task = get_task(config.task)
    try:
        noise = preset(config.teaching.teacher, dt=task.dt, criterion=config.teaching.criterion)
        task.make_teacher(noise, np.random.default_rng(0), task.make_env(**task.default_env_options))
    except SoaprlError as exc:
        raise SoaprlError(f"{source}: [teaching] {exc}") from None


def is_task_file_name(task: str) -> bool:
    """Whether a config's ``task`` names a task file (a path) rather than a registered task."""
    return task.endswith(".toml") or "/" in task or "\\" in task


def config_task(task: object, config_path: Path, aliases: Mapping[str, str] | None = None) -> object:
    """A config's ``task`` as the loader reads it: a relative task-file path is relative to the
    config's own folder (not the working directory), and a name in ``aliases`` (the task file
    given on the command line, by its ``name``) is read as what it maps to."""
    if not isinstance(task, str):
        return task
    if aliases and task in aliases:
        return aliases[task]
    if is_task_file_name(task) and not Path(task).is_absolute():
        return str(config_path.parent / task)
    return task


def load_config(path: str | Path, *, task_aliases: Mapping[str, str] | None = None) -> ExperimentConfig:
    """Read and validate a TOML experiment config file (its ``task``: see `config_task`)."""
    path = Path(path)
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory, not a TOML experiment config")
    from soaprl.paths import special_kind

    if special_kind(path):  # /dev/zero would be read for ever
        raise SoaprlError(f"{path}: is {special_kind(path)}, not a TOML experiment config")
    try:
        data = load_toml(path.read_bytes().decode("utf-8"), str(path))
    except FileNotFoundError:
        raise SoaprlError(f"{path}: no such config file") from None
    except OSError as exc:
        raise SoaprlError(f"{path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise SoaprlError(f"{path}: not a TOML file (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as exc:
        raise SoaprlError(f"{path}: malformed TOML ({' '.join(str(exc).split())})") from None
    if "task" in data:
        data["task"] = config_task(data["task"], path, task_aliases)
    return parse_config(data, str(path))


def builtin_config_names(task: str) -> tuple[str, ...]:
    """Names of the experiment configs a task ships (its [`configs`][soaprl.task.Task.configs])."""
    from soaprl.task import get_task

    root = get_task(task).configs
    if root is None or not root.is_dir():
        return ()
    return tuple(sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml")))


def builtin_config(name: str, task: str = "cartpole") -> ExperimentConfig:
    """A config shipped with a task, e.g. ``cartpole-fig2`` or ``cartpole-fig2-quick``."""
    from soaprl.task import get_task

    known = builtin_config_names(task)
    if name not in known:
        raise SoaprlError(f"no built-in experiment {name!r} for {task}; known: {', '.join(known) or 'none'}")
    path = Path(get_task(task).configs) / f"{name}.toml"
    return parse_config(load_toml(path.read_text(), str(path)), name)
