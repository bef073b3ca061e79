"""`soaprl inspect FILE`: summarize a session (.db) or a reward file (.json)."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit
from soaprl.errors import SoaprlError


def session_summary(path: Path) -> tuple[dict, str]:
    """JSON summary and human text of a session file."""
    from soaprl.store.sessions import read_session

    s = read_session(path)
    eps = s.episodes
    summary = {
        "kind": "session",
        "path": str(path),
        "task": s.task,
        "teacher": s.config.get("teacher"),
        "seed": s.config.get("seed"),
        "soaprl_version": s.config.get("soaprl_version"),
        "schema_version": s.config.get("schema_version"),
        "episodes": len(eps),
        "episode_lengths": [e.length for e in eps],
        "preferences": [e.preference for e in eps],
        "corrections": [e.n_corrections for e in eps],
        "finished": bool(eps) and eps[-1].green_light,
        "content_hash": s.content_hash,
    }
    lines = [
        f"session {path}: task {s.task}, teacher {summary['teacher']}, seed {summary['seed']}",
        f"{len(eps)} finished episodes, {'finished' if summary['finished'] else 'unfinished'}",
        "  ep  steps  corrections  preference",
    ]
    lines += [f"  {e.index:2d}  {e.length:5d}  {e.n_corrections:11d}  {e.preference:+d}" for e in eps]
    return summary, "\n".join(lines)


@app.command()
def inspect(
    path: Path = typer.Argument(..., help="A session file (.db) or a reward file (.json)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Summarize a session or a reward file."""
    if path.suffix == ".json":
        try:
            from soaprl.objectives.describe import describe_reward
        except ImportError:
            raise SoaprlError("reward inspection is not available in this build") from None
        from soaprl.objectives.describe import diagnostics_line

        summary = describe_reward(path)
        # The diagnostics hold a per-iteration trace: one summary line for people instead.
        human = "\n".join(
            f"{k}: {diagnostics_line(v) if k == 'diagnostics' else v}"
            for k, v in summary.items() if not isinstance(v, list)
        )
    else:
        summary, human = session_summary(path)
    emit(summary, as_json, human)
