"""`soaprl learn-reward` and `soaprl plot-reward`: rewards from sessions, and their landscape."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError


@app.command("learn-reward")
def learn_reward(
    sessions: list[Path] = typer.Argument(..., metavar="SESSION.db",
                                          help="Session files (.db), in teaching order."),
    method: str = typer.Option(
        "soap", "--method", "-m", metavar="soap|reirl|reirlp|perceptron|bt", help="The learner."
    ),
    out: Path = typer.Option(..., "--out", "-o", metavar="REWARD.json",
                             help="Where to write the reward (.json)."),
    task_file: str = typer.Option(
        None, "--task", metavar="TASK.toml",
        help="The task file the sessions were taught on: needed for every session of a task file "
        "(a task file is code, so soaprl runs only one named here), wherever it is now."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing --out file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
    update: str = typer.Option(None, "--update", metavar="paper|bounded",
                               help="SOAP's step per comparison (default: as taught)."),
    green_light: bool = typer.Option(None, "--green-light/--no-green-light",
                                     help="soap, bt: the approved episode beats every earlier one "
                                     "(default: as taught)."),
    absorbing: bool = typer.Option(None, "--absorbing/--no-absorbing",
                                   help="An absorbing end of episode (default: as taught, else the task's)."),
    ensemble: int = typer.Option(
        None, "--ensemble", metavar="K",
        help="soap, bt: also draw K bootstrap members (the learner on the comparisons resampled "
        "with replacement), which RL's --consensus reads (docs/rl.md; 32 is the tasks' choice)."),
    ensemble_seed: int = typer.Option(0, "--ensemble-seed", metavar="N",
                                      help="Seed of the bootstrap."),
) -> None:
    """Learn a linear reward from recorded teaching sessions."""
    from soaprl.api import learn_reward as learn
    from soaprl.objectives.early_end import early_end_warning
    from soaprl.objectives.learners import get_learner
    from soaprl.paths import check_output, temp_artifact_name
    from soaprl.store.sessions import read_session
    from soaprl.taskfile import task_for

    chosen = {k: v for k, v in (("update", update), ("green_light", green_light),
                                ("absorbing", absorbing)) if v is not None}
    get_learner(method, chosen)  # an unknown method or option fails before any file is read
    if ensemble is not None:
        from soaprl.limits import check_int
        from soaprl.objectives.ensemble import check_ensemble

        check_ensemble(method, ensemble)
        check_int(ensemble_seed, "--ensemble-seed", low=0, high=2**63 - 1)
    if out.suffix != ".json":
        raise SoaprlError(f"--out must be a .json file, got {out}")
    check_output(out, "reward file", inputs=(*sessions, task_file), longest=temp_artifact_name(out),
                 force=force)
    loaded = [read_session(path) for path in sessions]
    if not loaded:
        raise SoaprlError("no sessions given: learning a reward needs at least one session file")
    # The recorded task file (or --task), checked against the first session's task and hash.
    task = task_for(loaded[0].config, f"{sessions[0]}: the session", task_file)
    reward = learn(loaded, method, options=chosen, task=task, ensemble=ensemble,
                   ensemble_seed=ensemble_seed)
    path = reward.save(out)
    epic = epic_to_reference(reward, task)
    summary = {
        "out": str(path),
        "method": reward.method,
        "task": reward.task,
        "sessions": [str(p) for p in sessions],
        "session_hashes": list(reward.sessions),
        "episodes": sum(len(s.episodes) for s in loaded),
        "scale": reward.scale,
        "stop": reward.config.get("stop"),
        "diagnostics": reward.config.get("diagnostics"),
        "epic_to_baseline": epic,
        "ensemble": None if reward.ensemble is None else int(reward.ensemble.shape[0]),
        "warning": early_end_warning(reward, loaded),
    }
    stop = reward.config.get("stop")
    stop_text = (
        f"; stopped: {stop['reason']} after {stop['iterations']} iterations "
        f"(subgradient norm {stop['subgradient_norm']:.3g})"
        if isinstance(stop, dict)
        else ""
    )
    epic_text = "n/a" if epic is None else f"{epic:.3f}"
    human = (
        f"{reward.method} reward from {len(loaded)} session(s), "
        f"{summary['episodes']} episodes -> {path}{stop_text}\n"
        f"EPIC distance to the {reward.task} baseline reward: {epic_text}"
    )
    if isinstance(summary["diagnostics"], dict):
        from soaprl.objectives.describe import diagnostics_line

        human += "\n" + diagnostics_line(summary["diagnostics"])
    if summary["warning"]:
        err_console.print(summary["warning"])
    emit(summary, as_json, human)


def epic_to_reference(reward, task, n_states: int = 20000) -> float | None:  # noqa: ANN001
    """EPIC distance to the task's engineered reward over its states (seed 0); None without one."""
    import numpy as np

    from soaprl.objectives.metrics import epic_distance

    ref = task.reference_reward
    if ref is None:
        return None
    try:
        return epic_distance(reward, ref.reward, ref.states(np.random.default_rng(0), n_states),
                             terminal=ref.terminal)
    except SoaprlError:
        return None  # e.g. a reward constant over the states


@app.command("plot-reward")
def plot_reward(
    reward_file: Path = typer.Argument(..., metavar="REWARD.json",
                                       help="A reward file written by learn-reward."),
    dims: str = typer.Option(
        None, "--dims", metavar="A,B",
        help="Two state dimensions by name (default: theta,x where the reward has them, else its "
        "first two)."
    ),
    out: Path = typer.Option(..., "--out", "-o", metavar="FILE.png",
                             help="Image file (.png, .pdf, .svg; no suffix: .png)."),
    fixed: str = typer.Option(
        "", "--fixed", metavar="NAME=V,...",
        help="Values of the other dimensions, e.g. xdot=0.1,thetadot=0 (else 0)."
    ),
    task: str = typer.Option(
        None, "--task", metavar="TASK", help="Check the reward against this task (a name or a task file)."
    ),
    force: bool = typer.Option(False, "--force", help="Replace an existing --out file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Plot a reward's landscape over two state dimensions (surface and top view)."""
    from soaprl.objectives.landscape import resolve_dims, save_landscape
    from soaprl.objectives.reward import LinearReward
    from soaprl.paths import check_output
    from soaprl.task import get_task

    held = _parse_fixed(fixed)
    if task is not None:
        checked = get_task(task)
        reward = LinearReward.load(reward_file, task=checked.name, spec=checked.reward_features(),
                                   task_hash=checked.source_hash)
    else:
        reward = LinearReward.load(reward_file)
    if dims is None:
        spec_names = list(reward.spec.names)
        names = ["theta", "x"] if {"theta", "x"} <= set(spec_names) else spec_names[:2]
    else:
        names = [d.strip() for d in dims.split(",") if d.strip()]
    resolve_dims(reward, names)  # bad --dims first, then the place to write
    check_output(out, "figure", inputs=(reward_file,), force=True)  # as given: a link, a device
    if not out.suffix and not out.is_dir():
        out = out.with_name(out.name + ".png")  # what matplotlib writes for a bare name
    check_output(out, "figure", inputs=(reward_file,), force=force)
    path = save_landscape(reward, names, out, fixed=held)
    emit(
        {"out": str(path), "dims": names, "fixed": held, "method": reward.method},
        as_json,
        f"{reward.method} reward landscape over {names[0]}, {names[1]} -> {path}",
    )


def _parse_fixed(text: str) -> dict[str, float]:
    import math

    held: dict[str, float] = {}
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        try:
            v: float | None = float(value)
        except ValueError:
            v = None
        if not sep or not name.strip() or v is None:
            raise SoaprlError(f"--fixed takes name=value pairs, e.g. xdot=0.1; got {item!r}")
        if not math.isfinite(v):
            raise SoaprlError(f"--fixed {name.strip()}: the value must be a finite number, "
                              f"got {value.strip()}")
        held[name.strip()] = v
    return held
