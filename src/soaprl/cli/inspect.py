"""`soaprl inspect FILE`: summarize a session (.db) or a reward file (.json)."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError


def session_summary(path: Path, task_file: str | None = None) -> tuple[dict, str]:
    """JSON summary and human text of a session file.

    ``task_check`` says whether the session's task can be found and is the one it was taught
    on (for a task file: the recorded path, or ``task_file``, with the recorded hash); with
    ``task_file`` given, a mismatch is an error instead.
    """
    from soaprl.store.sessions import read_session
    from soaprl.taskfile import recorded_task_check, task_for

    s = read_session(path)
    eps = s.episodes
    if task_file is not None:
        task_for(s.config, f"{path}: the session", task_file)  # named here: may be loaded
        check = "ok"
    else:
        # From the session alone: a recorded task file is hashed, never loaded (it is code).
        check = recorded_task_check(s.config, f"{path}: the session")
    summary = {
        "kind": "session",
        "path": str(path),
        "task": s.task,
        "task_file": s.config.get("task_file"),
        "task_hash": s.config.get("task_hash"),
        "task_check": check,
        "teacher": s.config.get("teacher"),
        "seed": s.config.get("seed"),
        "soaprl_version": s.config.get("soaprl_version"),
        "schema_version": s.config.get("schema_version"),
        "episodes": len(eps),
        "episode_lengths": [e.length for e in eps],
        "preferences": [e.preference for e in eps],
        "corrections": [e.n_corrections for e in eps],
        "finished": bool(eps) and eps[-1].green_light,
        # An episode committed when its steps ended whose questions were left open (schema 3).
        "pending": None if s.pending is None else s.pending.index,
        "content_hash": s.content_hash,
    }
    lines = [
        f"session {path}: task {s.task}, teacher {summary['teacher']}, seed {summary['seed']}",
        f"task file {s.config.get('task_file')}: {check}" if s.config.get("task_file") else
        f"task check: {check}",
        f"{len(eps)} finished episodes, {'finished' if summary['finished'] else 'unfinished'}",
        "  ep  steps  corrections  preference",
    ]
    lines += [f"  {e.index:2d}  {e.length:5d}  {e.n_corrections:11d}  {e.preference:+d}" for e in eps]
    if s.pending is not None:
        e = s.pending
        lines.append(f"  {e.index:2d}  {e.length:5d}  {e.n_corrections:11d}  awaiting its answers "
                     "(--resume asks them)")
    return summary, "\n".join(lines)


def file_kind(path: Path) -> str:
    """``session``, ``results`` or ``json`` by the file's content (not its name), or a
    one-line error for a missing, directory, empty or unknown file."""
    from soaprl.store.sqlite import is_sqlite

    sqlite = is_sqlite(path, "session, results or reward file")
    if path.stat().st_size == 0:
        raise SoaprlError(f"{path}: empty file, not a session, results or reward file")
    if sqlite:
        return "results" if _results_kind(path) else "session"
    return "json"


def _results_kind(path: Path) -> bool:
    # Read-only peek at meta.kind (plain text in a results file, JSON text in a session).
    import sqlite3

    from soaprl.store.results import KIND
    from soaprl.store.sqlite import connect_readonly

    try:
        conn = connect_readonly(path)
        try:
            row = conn.execute("SELECT value FROM meta WHERE key = 'kind'").fetchone()
        finally:
            conn.close()
    except (sqlite3.Error, UnicodeDecodeError):  # a flipped byte can make the text invalid UTF-8
        return False  # the session reader says what is wrong with it
    return row is not None and row[0] == KIND


@app.command()
def inspect(
    path: Path = typer.Argument(..., metavar="FILE",
                                help="A session (.db), results (.db) or reward (.json) file."),
    task_file: str = typer.Option(
        None, "--task", metavar="TASK", help="Check against this task (a name or a task file; for a "
        "session: the task file's new place if it moved)."
    ),
    verify: bool = typer.Option(
        False, "--verify", help="Check the whole file: SQLite's integrity check and every row's checksum."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object on stdout."),
) -> None:
    """Summarize a session, results or reward file (and check it with --verify)."""
    kind = file_kind(path)
    if kind == "json":
        try:
            from soaprl.objectives.describe import describe_reward
        except ImportError:
            raise SoaprlError("reward inspection is not available in this build") from None
        from soaprl.objectives.describe import diagnostics_line

        summary = describe_reward(path)
        if summary.get("warning"):
            err_console.print(summary["warning"])
        if task_file is not None:
            summary.update(_reward_against(path, task_file))
        if verify:
            summary["verified"] = True  # reading it whole is the check: no row is left unread
        # The diagnostics hold a per-iteration trace: one summary line for people instead.
        human = "\n".join(
            f"{k}: {diagnostics_line(v) if k == 'diagnostics' else v}"
            for k, v in summary.items() if not isinstance(v, list) and k != "warning"
        )
    elif kind == "results":
        from soaprl.store.results import summarize_results

        if task_file is not None:
            raise SoaprlError("--task checks a session or a reward file, not a results file")
        summary = summarize_results(path, verify=verify)
        by_kind = ", ".join(f"{n} {k}" for k, n in sorted(summary["jobs_by_kind"].items())) or "none"
        engines = ", ".join(f"{v} ({n} jobs)" for v, n in sorted(summary["engine_versions"].items()))
        human = (f"results {path}: {summary['jobs']} finished jobs ({by_kind}); "
                 f"engine versions: {engines or '-'}"
                 + ("; every row checked: ok" if verify else ""))
    else:
        summary, human = session_summary(path, task_file)
        if verify:
            from soaprl.store.sessions import verify_session

            check = verify_session(path)
            summary["verified"] = True
            human += (f"\nverified: {check['episodes']} episodes, "
                      + ("every checksum ok" if check["checksums"] else
                         "SQLite integrity ok (schema 1 has no checksums)"))
    emit(summary, as_json, human)


def _reward_against(path: Path, task_ref: str) -> dict:
    """Refuse a reward of another task (or task-file version); its EPIC distance to that task's."""
    from soaprl.cli.learn import epic_to_reference
    from soaprl.objectives.reward import LinearReward
    from soaprl.task import get_task

    task = get_task(task_ref)
    reward = LinearReward.load(path, task=task.name, spec=task.reward_features(),
                               task_hash=task.source_hash)
    ref = task.reference_reward
    return {
        "spec_matches_task": True,
        "task_hash": reward.task_hash,
        "epic_to_baseline": epic_to_reference(reward, task),
        "epic_note": ref.description if ref is not None else f"task {task.name} has no reference reward",
    }
