"""`soaprl teach TASK`: a teaching session (Algorithm 3) with a simulated teacher or a person."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import typer

from soaprl.cli import app, emit, err_console, interrupt, parse_floats
from soaprl.cli.envopts import check_env_options, check_start
from soaprl.errors import SoaprlError


def parse_env_options(items: list[str]) -> dict[str, object]:
    """Parse repeated ``--env KEY=VALUE`` (numbers, or comma-separated numbers)."""
    options: dict[str, object] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise SoaprlError(f"--env expects KEY=VALUE, got {item!r}")
        values = parse_floats(value, None, f"--env {key}")
        options[key.strip()] = values[0] if len(values) == 1 and "," not in value else values
    return options


def default_session_path(task: str, teacher: str, seed: int) -> Path:
    """runs/sessions/<task>-<teacher>-seed<N>-<time>.db."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path("runs") / "sessions" / f"{task}-{teacher}-seed{seed}-{stamp}.db"


@app.command()
def teach(
    ctx: typer.Context,
    task: str = typer.Argument(
        ..., help="Task to teach: a registered name (cartpole, visual-servo) or a task file (*.toml)."
    ),
    teacher: str = typer.Option(
        "noisy", help="oracle, noisy, human-like, human-like-anticipating, the literature's "
        "bpref-oracle/stochastic/myopic/skip/equal/mistake, mistake-0/5/10/20, d-coach, or keyboard."
    ),
    criterion: str = typer.Option(
        None, help="What a simulated teacher prefers (cart-pole: steps, steady; default: steps)."
    ),
    seed: int = typer.Option(0, help="Seed of the simulated teacher's noise."),
    init_state: str = typer.Option(
        None, help="Start state of every episode, comma-separated (cartpole: x,xdot,theta,thetadot; "
        "a task file: what its start_hook takes)."
    ),
    init_reward: Path = typer.Option(None, metavar="REWARD.json",
                                     help="Reward file whose w starts SOAP (w_1)."),
    init_policy: Path = typer.Option(None, metavar="SESSION.db",
                                     help="Session whose final policy to continue from."),
    resume: Path = typer.Option(None, metavar="SESSION.db", help="Continue this unfinished session file."),
    max_episodes: int = typer.Option(100, help="Stop after this many episodes."),
    session: Path = typer.Option(None, metavar="SESSION.db",
                                 help="Session file to write (default under runs/)."),
    reward_out: Path = typer.Option(None, metavar="REWARD.json",
                                    help="SOAP reward file (default: next to the session)."),
    credit_assignment: bool = typer.Option(
        None, "--credit-assignment/--no-credit-assignment",
        help="Spread each correction over 0.1-0.3 s of past steps (default: on for teachers "
        "who react late).",
    ),
    step_rule: str = typer.Option(
        None, help="COACH's step: plain (theta += alpha h e f, the paper's) or normalized "
        "(theta += alpha h e f / (f . f): a correction moves the action by alpha e on any "
        "features). Default: the task's (a task file's: normalized; built-in tasks: plain).",
    ),
    error_magnitude: float = typer.Option(
        None, help="COACH's error magnitude e (default: the task's; under the normalized step it "
        "is in action units, the policy's [-1, 1]).",
    ),
    coach_beta: float = typer.Option(
        None, help="Learning rate of COACH's human-feedback model (default: the task's, 0.4).",
    ),
    policy: str = typer.Option(
        "linear", help="linear: COACH on the task's features; mlp: a neural policy over the raw "
        "state taught by D-COACH (needs torch; --error-magnitude is then D-COACH's e).",
    ),
    env: list[str] = typer.Option([], help="Env parameter KEY=VALUE, e.g. masspole=0.2."),
    speed: float = typer.Option(0.5, help="Keyboard teacher: playback speed (1 = real time)."),
    keys: Path = typer.Option(
        None, help="Keyboard teacher: TOML keymap (default: $SOAPRL_KEYS, else "
        "~/.config/soaprl/keys.toml if it exists).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Teach TASK with corrections; record the session and learn the SOAP reward."""
    from soaprl.api import coach_config
    from soaprl.api import teach as api_teach
    from soaprl.objectives.reward import LinearReward
    from soaprl.paths import check_output, temp_artifact_name
    from soaprl.store.sessions import read_session, session_temp_name
    from soaprl.task import get_task
    from soaprl.teachers.base import PRESETS

    spec_task = get_task(task)
    if teacher not in (*PRESETS, "keyboard"):
        raise SoaprlError(f"unknown teacher {teacher!r}; choose from {', '.join(PRESETS)}, keyboard")
    from soaprl.limits import MAX_EPISODES, check_int

    check_int(max_episodes, "--max-episodes", high=MAX_EPISODES)
    if seed < 0:
        raise SoaprlError(f"--seed must be >= 0, got {seed}")
    if not (math.isfinite(speed) and speed > 0):
        raise SoaprlError(f"--speed must be a positive number (1 = real time), got {speed:g}")
    if criterion is not None and teacher == "keyboard":
        raise SoaprlError("--criterion is a simulated teacher's setting; a person prefers as they see fit")
    env_options: dict[str, object] = parse_env_options(env)
    if init_state is not None:
        # As long as the task's own start state, where it has one.
        default = spec_task.default_env_options.get("init_state")
        size = len(default) if default is not None else None
        env_options["init_state"] = tuple(parse_floats(init_state, size, "--init-state"))
    from soaprl.neural import check_policy_choice

    check_policy_choice(policy, None, "--policy")
    if policy == "mlp" and (step_rule is not None or coach_beta is not None):
        raise SoaprlError("--step-rule and --coach-beta are COACH's (the linear policy's); "
                          "D-COACH (--policy mlp) takes --error-magnitude")
    coach = coach_config(spec_task, credit_assignment, step_rule=step_rule,
                         error_magnitude=error_magnitude, beta=coach_beta)
    # Build the env once up front so bad parameters fail before any file is written.
    env_options = check_env_options(spec_task, env_options)
    if resume is None:
        check_start(spec_task, env_options)
    if resume is not None:
        _check_resume(ctx, resume, spec_task, session, dict(
            teacher=teacher, seed=seed, criterion=criterion, coach=coach.to_dict(),
            env_options=env_options, init_reward=init_reward, init_policy=init_policy))
    reward0 = (
        LinearReward.load(init_reward, task=spec_task.name, spec=spec_task.reward_features(),
                          task_hash=spec_task.source_hash)
        if init_reward is not None else None
    )
    policy0 = read_session(init_policy) if init_policy is not None else None
    if policy0 is not None:
        spec_task.check_identity(policy0.config, str(init_policy))
    if resume is not None:
        session_path = resume
    else:
        session_path = session or default_session_path(spec_task.name, teacher, seed)
        check_output(session_path, "session file", inputs=(init_reward, init_policy), exist_ok=True,
                     longest=session_temp_name(session_path))
        if session_path.exists():
            raise SoaprlError(f"{session_path} already exists; use --resume to continue it")
    reward_path = reward_out or session_path.with_suffix(".reward.json")
    # Checked now, not after minutes of teaching; only a resumed session's own default reward
    # is replaced (a named --reward-out never is, and never the session or another input).
    check_output(reward_path, "reward file", inputs=(session_path, init_reward, init_policy),
                 longest=temp_artifact_name(reward_path), force=resume is not None and reward_out is None,
                 force_hint="--reward-out with another name")
    if resume is not None:
        from soaprl.store.sessions import read_meta

        recorded = read_meta(resume)
        spec_task.check_identity(recorded, str(resume))
        taught_by = recorded.get("teacher")
        if taught_by == "keyboard" and teacher != "keyboard":
            raise SoaprlError(f"{resume} was taught with --teacher keyboard; resume it with that")
    kept = {"episodes": 0 if resume is None else len(read_session(resume, with_steps=False).episodes)}
    interrupt.set_note(lambda: f"{kept['episodes']} episodes kept in {session_path}; resume with: "
                               f"soaprl teach {task} --resume {session_path}" if session_path.exists()
                       else "nothing was recorded yet (no session file was created)")

    def progress(ep, w) -> None:  # noqa: ANN001
        kept["episodes"] = ep.index + 1
        pref = {1: "better", -1: "worse", 0: "-"}[ep.preference]
        err_console.print(
            f"episode {ep.index:3d}: {ep.length:5d} steps, return {ep.baseline_return:9.1f}, "
            f"{ep.n_corrections:4d} corrections, preference {pref}"
            + ("  [green light]" if ep.green_light else "")
        )

    # The same front door as the Python API's (which opens and closes a keyboard window).
    result = api_teach(
        spec_task, teacher=teacher, seed=seed, session=session_path,
        max_episodes=max_episodes if resume is None or _given(ctx, "max_episodes") else None,
        env_options=env_options, init_reward=reward0, init_policy=policy0,
        resume=resume is not None, criterion=criterion, credit_assignment=credit_assignment,
        step_rule=None if policy == "mlp" else step_rule,
        error_magnitude=None if policy == "mlp" else error_magnitude,
        coach_beta=coach_beta, policy=policy,
        neural={"error_magnitude": error_magnitude} if policy == "mlp" and error_magnitude else None,
        on_episode=progress, speed=speed, keys=keys,
    )
    result.reward.save(reward_path)
    from soaprl.objectives.early_end import early_end_warning

    warning = early_end_warning(result.reward)
    for line in ([warning] if warning else []) + list(result.warnings):
        err_console.print(line)
    eps = result.session.episodes
    solved = result.solved
    summary = {
        "task": spec_task.name,
        "task_file": spec_task.source if spec_task.source_hash is not None else None,
        # A resumed session goes on with its own teacher and seed.
        "teacher": result.session.config.get("teacher", teacher),
        "seed": result.session.config.get("seed", seed),
        "episodes": len(eps),
        "episode_lengths": [e.length for e in eps],
        "returns": [e.baseline_return for e in eps],
        "corrections": int(sum(e.n_corrections for e in eps)),
        "solved": solved,
        "session": str(session_path),
        "reward": str(reward_path),
        "reward_norm": float(np.linalg.norm(result.reward.w)),
        "stopped": result.stopped is not None,
        "warning": warning,
        "warnings": [*([warning] if warning else []), *result.warnings],
        # The final policy with nobody correcting (soaprl.teaching.check_alone).
        "alone": result.alone.to_dict() if result.alone is not None else None,
    }
    human = (
        f"taught {spec_task.name} in {len(eps)} episodes ({'solved' if solved else 'not solved'}); "
        f"last episode {eps[-1].length if eps else 0} steps\n"
        f"session: {session_path}\nSOAP reward: {reward_path}"
    )
    if result.alone is not None:
        a = result.alone
        runs = ", ".join(f"{s}: {n} steps" for s, n in zip(a.starts, a.lengths, strict=True))
        human += (f"\nthe policy alone (no corrections): did the task from {sum(a.solved)} of "
                  f"{len(a.solved)} starts ({runs})")
    if result.stopped is not None:
        human += (f"\nstopped before the green light; continue with: soaprl teach {task} "
                  f"--teacher {teacher} --resume {session_path}")
    emit(summary, as_json, human)


def _given(ctx: typer.Context, name: str) -> bool:
    """True when the user typed the option (not its default)."""
    # By name: typer may vendor its own click, whose ParameterSource is another class.
    source = ctx.get_parameter_source(name)
    return source is not None and source.name not in ("DEFAULT", "DEFAULT_MAP")


def _check_resume(ctx: typer.Context, resume: Path, task, session: Path | None,  # noqa: ANN001
                  values: dict) -> None:
    """Refuse options that contradict the resumed session (see `soaprl.cli.resume`)."""
    from soaprl.cli.resume import check_resume
    from soaprl.store.sessions import read_meta

    recorded = read_meta(resume)
    task.check_identity(recorded, str(resume))
    if session is not None and session.absolute() != resume.absolute():
        raise SoaprlError(f"--session {session} and --resume {resume} name two files; give one")
    flags = {"teacher": "teacher", "seed": "seed", "criterion": "criterion",
             "init_reward": "init_reward", "init_policy": "init_policy"}
    given = {k: v for k, v in values.items() if k in flags and _given(ctx, flags[k])}
    if any(_given(ctx, f) for f in ("credit_assignment", "step_rule", "error_magnitude", "coach_beta")):
        given["coach"] = values["coach"]
    if values["env_options"]:
        given["env_options"] = values["env_options"]
    config = recorded.get("config")
    check_resume(resume, config if isinstance(config, dict) else {}, given)
