"""`soaprl learn-reward` and `soaprl plot-reward`: rewards from sessions, and their landscape."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError


@app.command("learn-reward")
def learn_reward(
    sessions: list[Path] = typer.Argument(..., help="Session files (.db), in teaching order."),
    method: str = typer.Option(
        "soap", "--method", "-m", help="soap | reirl | reirlp | perceptron."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Where to write the reward (.json)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Learn a linear reward from recorded teaching sessions."""
    import numpy as np

    from soaprl.objectives.learners import check_sessions, get_learner
    from soaprl.objectives.metrics import epic_to_baseline
    from soaprl.store.sessions import read_session
    from soaprl.task import get_task

    learner = get_learner(method)  # an unknown method fails before any file is read
    if out.suffix != ".json":
        raise SoaprlError(f"--out must be a .json file, got {out}")
    loaded = [read_session(path) for path in sessions]
    if not loaded:
        raise SoaprlError("no sessions given: learning a reward needs at least one session file")
    task = get_task(loaded[0].task) if loaded[0].task else None
    if task is None:
        raise SoaprlError(f"{sessions[0]}: the session does not name its task")
    spec = task.reward_features()
    check_sessions(loaded, spec)  # refuse bad input before printing any progress
    err_console.print(f"learning a {method} reward from {len(loaded)} session(s)")
    reward = learner.learn(loaded, spec)
    path = reward.save(out)
    try:
        epic = epic_to_baseline(reward, np.random.default_rng(0), 20000)
    except SoaprlError:
        epic = None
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
    emit(summary, as_json, human)


@app.command("plot-reward")
def plot_reward(
    reward_file: Path = typer.Argument(..., help="A reward file written by learn-reward."),
    dims: str = typer.Option("theta,x", "--dims", help="Two state dimensions by name."),
    out: Path = typer.Option(..., "--out", "-o", help="Image file (.png, .pdf, .svg)."),
    fixed: str = typer.Option(
        "", "--fixed", help="Values of the other dimensions, e.g. xdot=0.1,thetadot=0 (else 0)."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Plot a reward's landscape over two state dimensions (surface and top view)."""
    from soaprl.objectives.landscape import save_landscape
    from soaprl.objectives.reward import LinearReward

    names = [d.strip() for d in dims.split(",") if d.strip()]
    held = _parse_fixed(fixed)
    reward = LinearReward.load(reward_file)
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
            v = float(value)
        except ValueError:
            v = math.nan
        if not sep or not name.strip() or not math.isfinite(v):
            raise SoaprlError(f"--fixed takes name=value pairs, e.g. xdot=0.1; got {item!r}")
        held[name.strip()] = v
    return held
