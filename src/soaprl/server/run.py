"""Starting a study server: open the store, make the participant links, serve with uvicorn."""

from __future__ import annotations

import secrets
from pathlib import Path

from soaprl.errors import SoaprlError
from soaprl.server.store import StudyStore, token_hash
from soaprl.server.study import Study, load_study


def open_state(study_file: str | Path, db: str | None, root: str | Path | None,
               admin_token: str | None, base_url: str):  # noqa: ANN201 (ServerState, links, token)
    """The server's state for ``study_file``: (state, new participant links, new admin token).

    ``db``: a PostgreSQL URL, or None for ``<root>/study.db``; ``root`` (default
    ``runs/studies/<study>``) holds the sessions being taught and ``links.txt``.
    """
    from soaprl.server.app import ServerState, ensure_participants

    study: Study = load_study(study_file)
    folder = Path(root) if root is not None else Path("runs") / "studies" / study.name
    folder.mkdir(parents=True, exist_ok=True)
    store = StudyStore(db or str(folder / "study.db"), study.name)
    recorded = store.meta("study_file_hash")
    if recorded is not None and recorded != study.source_hash and store.count():
        raise SoaprlError(f"{study_file}: the study file changed since participants joined "
                          "(a study must not change under its participants); use a new name")
    store.set_meta("study_file_hash", study.source_hash)
    store.set_meta("study_file", study.raw)
    new_admin = None
    if admin_token is not None:
        store.set_meta("admin_hash", token_hash(admin_token))
    elif store.meta("admin_hash") is None:
        new_admin = secrets.token_urlsafe(18)
        store.set_meta("admin_hash", token_hash(new_admin))
    links = ensure_participants(study, store, folder / "links.txt", base_url)
    state = ServerState(study=study, store=store, root=folder, admin_hash=store.meta("admin_hash"))
    return state, links, new_admin


def check_port(host: str, port: int) -> None:
    """Refuse, in one line, an address that cannot be listened on (before anything is made)."""
    import socket

    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        with socket.socket(family) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
            probe.bind((host, port))
            probe.listen(1)
    except OSError as exc:
        raise SoaprlError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None


def serve(state, host: str, port: int) -> None:  # noqa: ANN001
    """Serve until interrupted (uvicorn, one process)."""
    import uvicorn

    from soaprl.server.app import build_app

    config = uvicorn.Config(build_app(state), host=host, port=port, log_level="warning",
                            ws_max_size=64 * 1024, ws_ping_interval=5, ws_ping_timeout=10)
    uvicorn.Server(config).run()
