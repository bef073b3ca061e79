"""`soaprl serve STUDY.toml` and `soaprl study export STUDY.toml`: the study server's commands."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError


def _need_server() -> None:
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError:
        raise SoaprlError("the study server needs its extra: pip install 'soaprl[server]'") from None


@app.command()
def serve(
    study: Path = typer.Argument(..., help="Study file (TOML, see docs/studies.md)."),
    host: str = typer.Option("127.0.0.1", help="Address to listen on (default: this machine only)."),
    port: int = typer.Option(8000, help="Port."),
    db: str = typer.Option(None, help="postgresql://... to share the store between servers "
                                      "(default: SQLite under runs/studies/<study>/)."),
    root: Path = typer.Option(None, help="Working folder (default runs/studies/<study>)."),
    admin_token: str = typer.Option(None, envvar="SOAPRL_ADMIN_TOKEN",
                                    help="Admin token (default: made and printed on first start)."),
    public_url: str = typer.Option(None, help="The address participants open, e.g. "
                                   "https://study.example.org (behind a proxy): used for the links "
                                   "and accepted by the Origin check."),
) -> None:
    """Serve STUDY to participants in their browsers (live teaching, questionnaire, dashboard)."""
    _need_server()
    from soaprl.server.run import check_port, local_base, open_state, public_base
    from soaprl.server.run import serve as run

    if not 0 < port < 65536:
        raise SoaprlError(f"--port must be in 1..65535, got {port}")
    base = public_base(public_url) if public_url is not None else None
    check_port(host, port)
    if base is None:
        base = local_base(host, port)
    state, links, admin = open_state(study, db, root, admin_token, base)
    err_console.print(f"study {state.study.name}: {state.store.count()} participants; "
                      f"links in {state.root / 'links.txt'}")
    for link in links:
        err_console.print(f"  new participant: {link}")
    if state.study.recruitment is not None:
        err_console.print(f"panel entry link: {base}/join?{state.study.recruitment.id_params[0]}=...")
    if admin is not None:
        err_console.print(f"admin dashboard: {base}/admin?token={admin}  (shown once; keep it)")
    run(state, host, port, base if public_url is not None else None)


study_app = typer.Typer(help="Study data: export sessions and answers.", no_args_is_help=True)
app.add_typer(study_app, name="study")


@study_app.command("export")
def export(
    study: Path = typer.Argument(..., help="Study file."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder to write sessions and answers.csv to."),
    db: str = typer.Option(None, help="The study's PostgreSQL URL (default: its SQLite store)."),
    root: Path = typer.Option(None, help="Working folder (default runs/studies/<study>)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Write every session of STUDY (ordinary soaprl session files) and its answers as CSV."""
    from soaprl.paths import check_output_folder, claim_folder
    from soaprl.server.app import ServerState, study_sessions
    from soaprl.server.run import STUDY_MARKER
    from soaprl.server.store import StudyStore
    from soaprl.server.study import load_study
    from soaprl.store.sessions import verify_session

    loaded = load_study(study)
    folder = Path(root) if root is not None else Path("runs") / "studies" / loaded.name
    # Checked before anything is read or written: the folder read, the store, the output.
    claim_folder(folder, "serve", markers=(STUDY_MARKER, "study.db"), option="--root",
                 replaced="it is not a study's working folder")
    check_output_folder(out, "the export folder")
    if out.exists() and any(out.iterdir()):
        raise SoaprlError(f"{out}: exists and is not empty; give a new folder")
    if db is None and not (folder / "study.db").exists() and not (folder / "study.db").is_symlink():
        raise SoaprlError(f"{folder / 'study.db'}: no store of study {loaded.name} (give --db or --root)")
    store = StudyStore(db or str(folder / "study.db"), loaded.name, create=False)
    state = ServerState(study=loaded, store=store, root=folder, admin_hash="")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, data in study_sessions(state):
        path = out / name
        path.write_bytes(data)
        verify_session(path)  # a copy that does not verify is reported, not passed on
        written.append(str(path))
    (out / "answers.csv").write_text(store.answers_csv())
    # Per episode, with its pace: the episodes the server could not show at full pace are flagged.
    (out / "episodes.csv").write_text(store.episodes_csv([Path(p) for p in written]))
    store.close()
    from soaprl.server.store import below_pace
    from soaprl.store.sessions import read_session

    slow = {}
    for path in written:
        s = read_session(path)
        flagged = [e.index for e in (*s.episodes, *([s.pending] if s.pending else []))
                   if below_pace(e.extra)]
        if flagged:
            slow[Path(path).name] = flagged
    emit({"sessions": written, "answers": str(out / "answers.csv"),
          "episodes": str(out / "episodes.csv"), "below_pace": slow}, as_json,
         f"{len(written)} sessions, answers.csv and episodes.csv written to {out}"
         + (f"; episodes below pace in {len(slow)} sessions (see episodes.csv)" if slow else ""))
