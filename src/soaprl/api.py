"""soaprl's public functions: teach, learn a reward, train, read a session.

These are what ``import soaprl`` exposes (``soaprl.teach``, ``soaprl.learn_reward``,
``soaprl.train``, ``soaprl.read_session``) and what the command line is a thin layer over.
They take a task by registered name, task-file path or [`Task`][soaprl.task.Task], and
files or objects interchangeably (a reward as a [`LinearReward`][soaprl.objectives.reward.LinearReward]
or its JSON file, a session as a [`Session`][soaprl.trajectory.Session] or its SQLite file).
Bad input raises a one-line [`SoaprlError`][soaprl.errors.SoaprlError] before anything is written.

Everything else in the package is internal: its names may change between minor versions.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.coach import CoachConfig
from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.rl.training import RunResult, TrainConfig
from soaprl.store.sessions import read_session
from soaprl.task import Task, TaskLike, get_task, register_task, task_names
from soaprl.teachers.base import Teacher
from soaprl.teaching import EpisodeCallback, TeachConfig, TeachResult
from soaprl.trajectory import Session

__all__ = ["TrainResult", "learn_reward", "policy_weights", "teach", "train", "train_config"]

SessionLike = Session | TeachResult | str | Path
"""A session: read from its file, or one already in memory."""
RewardLike = LinearReward | str | Path
"""A reward: a [`LinearReward`][soaprl.objectives.reward.LinearReward] or its JSON file."""
PolicyLike = LinearPolicy | Session | TeachResult | str | Path
"""A taught policy: a [`LinearPolicy`][soaprl.policy.LinearPolicy], its JSON file, or a session (its final
policy)."""


def _task_ref(task: TaskLike) -> tuple[Task, str]:
    """The task and the string that names it in configs (which other processes look up)."""
    resolved = get_task(task)
    if resolved.source_hash is not None:
        # A task file is recorded by its absolute path, so a session resumes from anywhere.
        return resolved, str(resolved.source)
    if resolved.name not in task_names():
        # A Task built in Python: register it so configs can name it (in this process only).
        register_task(resolved.name, lambda: resolved)
    elif get_task(resolved.name) is not resolved:
        raise SoaprlError(f"another task is registered as {resolved.name!r}; give this one "
                          "another name or register it with replace=True")
    return resolved, resolved.name


def default_session_path(task: str, teacher: str, seed: int) -> Path:
    """``runs/sessions/<task>-<teacher>-seed<N>-<time>.db``, where [`teach`][soaprl.api.teach] records by
    default."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / "sessions" / f"{task}-{teacher}-seed{seed}-{stamp}.db"


def coach_config(task: Task, credit_assignment: bool | None, *, step_rule: str | None = None,
                 error_magnitude: float | None = None, beta: float | None = None) -> CoachConfig:
    """COACH's settings: the task's (`Task.coach`), then the ones given (None: the task's);
    ``credit_assignment`` None is automatic (on for teachers who react late)."""
    base = CoachConfig.for_task(task.coach, step_rule=step_rule, error_magnitude=error_magnitude,
                                beta=beta)
    if credit_assignment is False:
        return replace(base, credit_delays=(0,), credit_weights=())
    if credit_assignment is True:
        return base.resolved(task.dt, teacher_reacts_late=True)
    return base


def teach(
    task: TaskLike = "cartpole",
    *,
    teacher: str | Teacher = "noisy",
    seed: int = 0,
    session: str | Path | None = None,
    max_episodes: int | None = None,
    env_options: Mapping[str, Any] | None = None,
    init_reward: RewardLike | None = None,
    init_policy: SessionLike | None = None,
    resume: bool = False,
    criterion: str | None = None,
    credit_assignment: bool | None = None,
    step_rule: str | None = None,
    error_magnitude: float | None = None,
    coach_beta: float | None = None,
    policy: str = "linear",
    neural: Mapping[str, Any] | None = None,
    soap_alpha: float = 1.0,
    on_episode: EpisodeCallback | None = None,
    speed: float = 0.5,
    keys: Any = None,
    extra_meta: Mapping[str, Any] | None = None,
) -> TeachResult:
    """Teach ``task`` with corrections (COACH) and learn its SOAP reward (Algorithm 3).

    Episodes run until the teacher's green light or ``max_episodes``; each finished episode
    is committed to the session file ``session`` (default: `default_session_path`)
    before the next starts, so ``resume=True`` continues it after a crash or an Esc.

    Args:
        task: A registered task name, a task file (``*.toml``) or a [`Task`][soaprl.task.Task].
        teacher: A simulated teacher preset (``oracle``, ``noisy``, ``human-like``, ...),
            ``keyboard`` (a person at a pygame window), or any
            `Teacher`.
        seed: Seed of the simulated teacher's noise.
        session: The session file to write (or, with ``resume``, to continue).
        max_episodes: Stop after this many episodes even without the green light (default
            100; a resumed session keeps its own budget unless this is given).
        env_options: Options of the task's env (``init_state``, masses, ...).
        init_reward: A reward whose weights start SOAP (the paper's second run).
        init_policy: A session whose final policy and human-feedback model to continue.
        resume: Continue the unfinished session file ``session``.
        criterion: What a simulated teacher's preferences compare (task-specific).
        credit_assignment: Spread corrections over 0.1-0.3 s of past steps (None: on for
            teachers who react late).
        step_rule: COACH's step, ``plain`` (theta += alpha h e f, the paper's) or
            ``normalized`` (theta += alpha h e f / (f . f): the action moves by alpha e whatever
            the features); None: the task's (a task file's default is ``normalized``).
        error_magnitude: COACH's e (None: the task's).
        coach_beta: The learning rate of COACH's human-feedback model (None: the task's).
        policy: ``linear`` (COACH on the task's features) or ``mlp``: a neural policy over the
            raw state taught by D-COACH (`soaprl.neural`; needs torch).
        neural: ``mlp`` only: ``hidden``, ``activation`` and D-COACH's settings
            (``error_magnitude``, ``learning_rate``, ``buffer_size``, ``batch_size``,
            ``replay_every``).
        soap_alpha: SOAP's step size alpha (eq. 5).
        on_episode: Called with each finished episode and the SOAP weights after it.
        speed: Playback speed of the keyboard teacher's window (1 = real time).
        keys: The keyboard teacher's keymap (a `KeyMap` or a
            TOML file; None: ``$SOAPRL_KEYS``, else ``~/.config/soaprl/keys.toml``).
        extra_meta: JSON-ready entries added to a new session's metadata (e.g. a study's).

    Returns:
        The [`TeachResult`][soaprl.teaching.TeachResult]: the session as recorded, the SOAP reward,
        the taught policy, whether the teacher was satisfied, the final policy's rollouts
        without the teacher (``alone``) and any ``warnings``.
    """
    from soaprl.teaching import teach as run_teach

    _check_teach_args(teacher, seed, max_episodes, env_options, soap_alpha)
    spec, ref = _task_ref(task)
    preset = teacher if isinstance(teacher, str) else "custom"
    if resume and session is None:
        raise SoaprlError("resume=True needs the session file to continue (session=...)")
    path = Path(session) if session is not None else default_session_path(spec.name, preset, seed)
    if not resume and path.exists():
        raise SoaprlError(f"{path} already exists; pass resume=True to continue it")
    coach = coach_config(spec, credit_assignment, step_rule=step_rule,
                         error_magnitude=error_magnitude, beta=coach_beta)
    options = dict(env_options or {})
    try:  # bad env options fail here, before a session file exists
        spec.make_env(**{**spec.default_env_options, **options})
    except TypeError as exc:
        raise SoaprlError(f"bad env option for {spec.name}: {exc}") from None
    from soaprl.neural import check_policy_choice

    neural = check_policy_choice(policy, None if neural is None else dict(neural))
    config = TeachConfig(task=ref, teacher=preset, seed=seed, env_options=options,
                         max_episodes=100 if max_episodes is None else max_episodes,
                         soap_alpha=soap_alpha, coach=coach, criterion=criterion,
                         policy=policy, neural=neural)
    reward0 = _reward(init_reward, spec) if init_reward is not None else None
    # A session, not a bare policy: teaching continues its human-feedback model too.
    session0 = _as_session(init_policy) if init_policy is not None else None
    person = None
    if teacher == "keyboard":
        from soaprl.store.sessions import read_meta
        from soaprl.teachers.keyboard import KeyboardTeacher

        # Draw the env the session teaches on (a resumed session keeps its own options).
        drawn = read_meta(path)["config"]["env_options"] if resume else options
        person = KeyboardTeacher.for_task(spec, speed=speed, keymap=keys, env_options=drawn)
    elif not isinstance(teacher, str):
        person = teacher
    try:
        return run_teach(config, path, teacher=person, init_reward=reward0, init_policy=session0,
                         resume=resume, on_episode=on_episode,
                         max_episodes=max_episodes if resume else None,
                         extra_meta=dict(extra_meta) if extra_meta else None)
    finally:
        if teacher == "keyboard" and person is not None:
            person.close()


def _check_teach_args(teacher: Any, seed: Any, max_episodes: Any, env_options: Any,
                      soap_alpha: Any) -> None:
    """Refuse arguments of the wrong type or range in one line, before any work."""
    import math

    from soaprl.limits import MAX_EPISODES, check_int
    from soaprl.teachers.base import PRESETS

    check_int(seed, "seed", low=0, high=2**63 - 1)
    if max_episodes is not None:  # None: 100 for a new session, a resumed one keeps its budget
        check_int(max_episodes, "max_episodes", high=MAX_EPISODES)
    if isinstance(teacher, str):
        if teacher not in (*PRESETS, "keyboard"):
            raise SoaprlError(f"unknown teacher {teacher!r}; choose from {', '.join(PRESETS)}, keyboard")
    elif not all(callable(getattr(teacher, m, None)) for m in ("correction", "preference", "green_light")):
        raise SoaprlError(f"teacher: expected a preset name or a Teacher (correction, preference, "
                          f"green_light), got {type(teacher).__name__}")
    if env_options is not None and not isinstance(env_options, Mapping):
        raise SoaprlError(f"env_options: expected a mapping of option names to values, got "
                          f"{type(env_options).__name__}")
    if isinstance(soap_alpha, bool) or not isinstance(soap_alpha, int | float) or not (
            math.isfinite(soap_alpha) and soap_alpha > 0):
        raise SoaprlError(f"soap_alpha: expected a positive number, got {soap_alpha!r}")


def _as_session(source: SessionLike) -> Session:
    if isinstance(source, Session):
        return source
    if isinstance(source, TeachResult):
        return source.session
    if isinstance(source, str | Path):
        return read_session(source)
    raise SoaprlError(f"expected a session (a Session, a TeachResult or a file), got "
                      f"{type(source).__name__}")


def _reward(source: RewardLike, task: Task) -> LinearReward:
    """A reward checked against the task (name, features, task-file version)."""
    spec = task.reward_features()
    if isinstance(source, LinearReward):
        source.check_task(task.name, spec, task_hash=task.source_hash)
        return source
    if isinstance(source, str | Path):
        path = Path(source)
        if path.is_dir():
            raise SoaprlError(f"{path}: is a directory, not a reward file")
        return LinearReward.load(path, task=task.name, spec=spec, task_hash=task.source_hash)
    raise SoaprlError(f"expected a reward (a LinearReward or a JSON file), got {type(source).__name__}")


def learn_reward(
    sessions: SessionLike | Sequence[SessionLike],
    method: str = "soap",
    *,
    options: Mapping[str, Any] | None = None,
    task: TaskLike | None = None,
    ensemble: int | None = None,
    ensemble_seed: int = 0,
) -> LinearReward:
    """Learn a linear reward from taught sessions (in teaching order).

    Args:
        sessions: One session or several (files, [`Session`][soaprl.trajectory.Session] or
            [`TeachResult`][soaprl.teaching.TeachResult] objects), all of one task.
        method: ``soap``, ``reirl``, ``reirlp``, ``perceptron`` or ``bt`` (Bradley-Terry).
        options: The learner's settings (fields of its config dataclass).
        task: The task, where the sessions' recorded task file moved (default: the recorded one).
        ensemble: Also draw this many bootstrap members (``soap`` and ``bt``: the same learner
            on the comparisons resampled with replacement; `soaprl.objectives.ensemble`), which
            PoWER's ``consensus`` reads. None: the reward alone.
        ensemble_seed: Seed of the resampling (one seed, one ensemble).

    Returns:
        The [`LinearReward`][soaprl.objectives.reward.LinearReward] over the task's reward features;
        ``reward.save(path)`` writes it as JSON.
    """
    from soaprl.objectives.learners import check_sessions, get_learner
    from soaprl.taskfile import task_for

    learner = get_learner(method, options)  # an unknown method fails before a file is read
    items = [sessions] if isinstance(sessions, Session | TeachResult | str | Path) else list(sessions)
    loaded = [_as_session(s) for s in items]
    if not loaded:
        raise SoaprlError("no sessions given: learning a reward needs at least one session")
    first = loaded[0].path or "the first session"
    if isinstance(task, Task):
        resolved = task
        resolved.check_identity(loaded[0].config, first)
    else:
        resolved = task_for(loaded[0].config, first, task)
    spec = resolved.reward_features()
    check_sessions(loaded, spec)
    seen: dict[str, str] = {}
    for i, s in enumerate(loaded):
        label = s.path or f"session #{i}"
        if s.content_hash in seen:
            # Counting one session's episodes twice would weigh its preferences double.
            raise SoaprlError(f"{label}: the same session as {seen[s.content_hash]} (given twice)")
        seen[s.content_hash] = label
    reward = learner.learn(loaded, spec)
    if ensemble is None:
        return reward
    from soaprl.objectives.ensemble import add_ensemble

    return add_ensemble(learner, reward, loaded, spec, ensemble, ensemble_seed)


def policy_weights(source: PolicyLike, task: Task) -> np.ndarray:
    """Flat weights of a taught policy (a policy JSON, a session's final policy), checked."""
    from soaprl.features import RBFSpec

    spec = task.policy_features()
    what = str(source) if isinstance(source, str | Path) else "the initial policy"
    if isinstance(source, str | Path):
        path = Path(source)
        if not path.exists():
            raise SoaprlError(f"{path}: no such file")
        if path.is_dir():
            raise SoaprlError(f"{path}: is a directory, not a session or policy file")
        source = LinearPolicy.load(path) if path.suffix == ".json" else read_session(path, with_steps=False)
    if isinstance(source, TeachResult):
        source = source.session
    if isinstance(source, LinearPolicy):
        if not source.spec.same_as(spec):
            raise SoaprlError(f"{what}: the policy's features do not match the {task.name} task's")
        theta = source.theta
    elif isinstance(source, Session):
        task.check_identity({"task": source.task, "task_hash": source.config.get("task_hash")}, what)
        if source.policy_theta is None:
            raise SoaprlError(f"{what}: session has no finished episode, so no taught policy")
        recorded = source.config.get("policy_features")
        if isinstance(recorded, dict) and not RBFSpec.from_dict(recorded).same_as(spec):
            raise SoaprlError(f"{what}: the session's policy features do not match the "
                              f"{task.name} task's")
        theta = source.policy_theta
    else:
        raise SoaprlError(f"expected a policy (a LinearPolicy, a session or a file), got "
                          f"{type(source).__name__}")
    theta = np.asarray(theta, dtype=np.float64)
    if not np.all(np.isfinite(theta)):
        raise SoaprlError(f"{what}: the taught policy has non-finite weights")
    expected = int(task.action_dim) * spec.n_features
    if theta.size != expected:
        # Checked here, before a results file is made for runs that could not start.
        rows = theta.shape[0] if theta.ndim == 2 else "?"
        raise SoaprlError(f"{what}: the policy has {rows} weight rows ({theta.size} weights); the "
                          f"{task.name} task acts in {task.action_dim} dimension(s) of "
                          f"{spec.n_features} features ({expected} weights)")
    return theta.reshape(-1)


def train_config(
    task: TaskLike,
    *,
    reward: RewardLike | None = None,
    scenario: str | None = None,
    episodes: int = 1000,
    engine: str = "linear",
    method: str = "power",
    init_policy: PolicyLike | None = None,
    seed: int = 0,
    eval_every: int = 10,
    max_steps: int | None = None,
    options: Mapping[str, Any] | None = None,
) -> TrainConfig:
    """The `TrainConfig` [`train`][soaprl.api.train] runs (arguments as there)."""
    from soaprl.limits import MAX_EPISODES, MAX_STEPS, check_int

    check_int(episodes, "episodes", high=MAX_EPISODES)
    if max_steps is not None:
        check_int(max_steps, "max_steps", high=MAX_STEPS)
    check_int(eval_every, "eval_every", high=MAX_EPISODES)
    check_int(seed, "seed", low=0, high=2**63 - 1)
    if engine != "linear" and method != "power":
        # The method is the linear engine's policy search; an SB3 engine would ignore it.
        raise SoaprlError(f"--method {method} is the linear engine's policy search; the {engine} "
                          "engine trains its own network (leave --method out)")
    spec, ref = _task_ref(task)
    if isinstance(task, str | Path):
        ref = str(task)  # as given, as ``soaprl train`` always recorded it (results keys)
    chosen = spec.scenario(scenario)
    body, name = None, "baseline"
    if reward is not None and not (isinstance(reward, str) and reward == "baseline"):
        loaded = _reward(reward, spec)
        body, name = loaded.to_dict(), loaded.method
    theta, actor = None, None
    if init_policy is not None:
        if not chosen.reuse:
            raise SoaprlError(f"--init-policy cannot start scenario {chosen.name!r}: "
                              "the taught policy does not fit its action space")
        actor = neural_actor(init_policy, spec)
        if actor is None:
            theta = tuple(float(v) for v in policy_weights(init_policy, spec))
        elif engine == "linear":
            raise SoaprlError("--init-policy: the session taught a neural policy (D-COACH); it "
                              "starts the sb3 engines: --engine sb3-sac or sb3-ppo")
    return TrainConfig(task=ref, scenario=chosen.name, reward=body, reward_name=name,
                       init_theta=theta, method=method, search=dict(options or {}),
                       episodes=episodes, eval_every=eval_every, max_steps=max_steps, seed=seed,
                       engine=engine, init_actor=actor)


def neural_actor(source: PolicyLike, task: Task) -> dict[str, Any] | None:
    """``{"arch", "theta"}`` of a session that taught a neural policy (D-COACH), else None."""
    if isinstance(source, str | Path) and Path(source).suffix != ".json" and Path(source).is_file():
        source = read_session(source, with_steps=False)
    if isinstance(source, TeachResult):
        source = source.session
    if not isinstance(source, Session) or "policy_arch" not in source.config:
        return None
    task.check_identity({"task": source.task, "task_hash": source.config.get("task_hash")},
                        "--init-policy")
    if source.policy_theta is None:
        raise SoaprlError("--init-policy: the session has no finished episode, so no taught policy")
    return {"arch": dict(source.config["policy_arch"]),
            "theta": [float(v) for v in np.asarray(source.policy_theta).reshape(-1)]}


@dataclass(frozen=True)
class TrainResult:
    """What [`train`][soaprl.api.train] produced: the config and every run's two learning curves."""

    config: TrainConfig
    """The training config (its `config_hash` keys the runs)."""
    runs: tuple[RunResult, ...]
    """One [`RunResult`][soaprl.rl.training.RunResult] per run, in run order."""
    skipped: int = 0
    """Runs read back from the results store instead of computed."""

    def final_env_returns(self) -> np.ndarray:
        """Each run's final evaluation: the env's return of the policy without exploration."""
        return np.array([r.eval_env_returns[-1] for r in self.runs])


def _unguarded_note(pid: int) -> Path:
    """Where a worker that re-ran an unguarded script tells the parent process ``pid``."""
    import tempfile

    return Path(tempfile.gettempdir()) / f"soaprl-unguarded-script-{pid}"


def _rerun_by_a_worker() -> bool:
    """True while a spawned worker imports the parent's script (as ``__mp_main__``)."""
    import multiprocessing

    # multiprocessing marks a spawned child as inheriting until the parent's main is imported
    # (the flag its own "bootstrapping phase" check reads).
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def train(
    task: TaskLike,
    *,
    reward: RewardLike | None = None,
    scenario: str | None = None,
    runs: int = 1,
    episodes: int = 1000,
    engine: str = "linear",
    method: str = "power",
    init_policy: PolicyLike | None = None,
    seed: int = 0,
    eval_every: int = 10,
    max_steps: int | None = None,
    options: Mapping[str, Any] | None = None,
    workers: int | None = 1,
    out: str | Path | None = None,
    progress: Any = None,
    recompute: bool = False,
) -> TrainResult:
    """Train policies on ``task`` by RL under a learned reward (or the env's own).

    Each run is an independent learning curve seeded by ``SeedSequence(seed, spawn_key=(i,))``:
    the executed episodes, and the policy evaluated without exploration every ``eval_every``
    episodes from the scenario's start.

    Args:
        task: A registered task name, a task file or a [`Task`][soaprl.task.Task].
        reward: A learned reward (object or JSON file); None or ``"baseline"``: the env's reward.
        scenario: One of the task's transfer scenarios (default: its first).
        runs: Independent runs (seeds).
        episodes: Episodes per run.
        engine: ``linear`` (PoWER/CEM on the linear RBF policy), ``sb3-sac`` or ``sb3-ppo``
            (a neural policy; needs ``soaprl[sb3]``).
        method: The linear engine's policy search, ``power`` or ``cem``.
        init_policy: Start the linear engine from a taught policy (a session or a policy).
        seed: Root seed.
        eval_every: Evaluate the policy every this many episodes.
        max_steps: Step cap of an episode (None: the task's).
        options: Overrides of the engine's settings (search settings, or SB3 keyword arguments);
            ``{"sigma": "auto", "sigma_min": "auto"}`` scales PoWER's/CEM's exploration to the
            policy's features (a task file's default; docs/rl.md).
        workers: Processes (None: one per core). A task registered in Python exists only in
            this process: keep 1 for such a task, or give it as a task file.
        out: A results store (SQLite): finished runs are read back, new ones stored.
        progress: An object with ``start(what, total, done)``, ``advance()``, ``end()``.
        recompute: Recompute runs stored by another engine version instead of refusing.

    Returns:
        A [`TrainResult`][soaprl.api.TrainResult] with every run's curves.
    """
    from soaprl.experiments.jobs import train_runs
    from soaprl.limits import MAX_RUNS, check_int

    check_int(runs, "runs", high=MAX_RUNS)
    if workers != 1 and _rerun_by_a_worker():
        # A worker process soaprl spawned is re-running the calling script, which has no
        # ``if __name__ == "__main__":`` guard: stop here, quietly, and leave the parent a note
        # (its pool sees only a worker that died) so it can say why.
        _unguarded_note(os.getppid()).touch()
        raise SystemExit(3)
    config = train_config(task, reward=reward, scenario=scenario, episodes=episodes, engine=engine,
                          method=method, init_policy=init_policy, seed=seed, eval_every=eval_every,
                          max_steps=max_steps, options=options)
    from concurrent.futures.process import BrokenProcessPool

    note = _unguarded_note(os.getpid())
    try:
        results, stats = train_runs(config, runs, workers=workers, out=out, progress=progress,
                                    recompute=recompute)
    except (BrokenProcessPool, SoaprlError):
        if not note.exists():
            raise
        note.unlink(missing_ok=True)
        raise SoaprlError(
            f"soaprl.train(workers={workers}): the worker processes could not start. Workers "
            "are spawned and import the calling script again; put the call under "
            "'if __name__ == \"__main__\":' (or use workers=1)") from None
    return TrainResult(config=config, runs=tuple(results), skipped=int(stats.get("skipped", 0)))

