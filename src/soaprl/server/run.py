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
    from soaprl.paths import mark_folder
    from soaprl.server.app import ServerState, ensure_participants

    study: Study = load_study(study_file)
    if admin_token is not None:
        check_admin_token(admin_token)  # before anything is made
    folder = Path(root) if root is not None else Path("runs") / "studies" / study.name
    # Every file the server writes is checked before any is made: its folder, links.txt,
    # sessions/, the store.
    claim_study_folder(folder, "serve")
    store = StudyStore(db or str(folder / "study.db"), study.name)
    mark_folder(folder, "serve", STUDY_MARKER)
    recorded = store.meta("study_file_hash")
    if recorded is not None and recorded != study.source_hash and store.count():
        # Raising `participants` (and restarting) adds links; any other change is refused.
        before = store.meta("study_file")
        if not isinstance(before, dict) or _but_participants(before) != _but_participants(study.raw):
            raise SoaprlError(f"{study_file}: the study file changed since participants joined "
                              "(a study must not change under its participants; only "
                              "[study] participants may be raised); use a new name")
        if study.participants < store.count():
            raise SoaprlError(f"{study_file}: participants = {study.participants}, but "
                              f"{store.count()} participants already have links; it can only be raised")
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


#: The file that marks a folder as a study's working folder (``serve`` writes only into such a
#: folder, a new or an empty one).
STUDY_MARKER = ".soaprl-study"


def claim_study_folder(folder: Path, command: str) -> None:
    """Refuse, writing nothing, a ``--root`` that is not a study's own folder (or new or empty),
    and a ``links.txt``, ``study.db`` or ``sessions/`` in it that is not what it should be
    (a link, a device, a directory, another kind of file)."""
    from soaprl.paths import check_output, check_output_folder, claim_folder
    from soaprl.server.store import check_store_file
    from soaprl.store.sqlite import is_sqlite

    folder = Path(folder)
    claim_folder(folder, command, markers=(STUDY_MARKER, "study.db"), option="--root",
                 replaced="a study's study.db, links.txt and sessions/ would be written there")
    links = folder / "links.txt"
    check_output(links, "participant links file", exist_ok=True)
    if links.is_file() and is_sqlite(links, "links file"):
        raise SoaprlError(f"{links}: is an SQLite file, not the study's list of links")
    if (folder / "study.db").exists() or (folder / "study.db").is_symlink():
        check_store_file(str(folder / "study.db"))
    check_output_folder(folder / "sessions", "the sessions folder")


#: The shortest admin token accepted (it guards every participant's data).
MIN_ADMIN_TOKEN = 16


def check_admin_token(token: str) -> None:
    """Refuse an admin token shorter than `MIN_ADMIN_TOKEN` characters (an empty one too)."""
    if len(token) < MIN_ADMIN_TOKEN or not token.strip():
        raise SoaprlError(f"--admin-token (or $SOAPRL_ADMIN_TOKEN) must be at least {MIN_ADMIN_TOKEN} "
                          f"characters, got {len(token)}; leave it out to have one made")


def _but_participants(raw: dict) -> dict:
    study = {k: v for k, v in raw.get("study", {}).items() if k != "participants"}
    return {**raw, "study": study}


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


def public_base(url: str) -> str:
    """The ``--public-url`` as the links' base (``scheme://host[:port]``), or a one-line error.

    Participants reach the server there (a proxy's or load balancer's address); the pages use
    absolute paths, so a path prefix is refused.
    """
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(url.strip())
        parts.port  # noqa: B018 (a bad port raises here)
    except ValueError:
        raise SoaprlError(f"--public-url {url!r}: not a URL") from None
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise SoaprlError(f"--public-url {url!r}: give http(s)://host[:port]")
    if parts.username or parts.password or parts.query or parts.fragment or parts.path not in ("", "/"):
        raise SoaprlError(f"--public-url {url!r}: give only http(s)://host[:port] (no path, query "
                          "or user)")
    return f"{parts.scheme}://{parts.netloc}".lower()


def local_base(host: str, port: int) -> str:
    """The links' base without ``--public-url``: this machine's name for a wildcard address."""
    import socket

    if host in ("127.0.0.1", "::1", "localhost"):
        shown = "localhost"
    elif host in ("0.0.0.0", "::", ""):
        shown = socket.getfqdn()  # 0.0.0.0 is no address a participant can open
    else:
        shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}"


def serve(state, host: str, port: int, public_url: str | None = None) -> None:  # noqa: ANN001
    """Serve until interrupted (uvicorn, one process); ``public_url`` as in `build_app`."""
    import uvicorn

    from soaprl.server.app import build_app

    config = uvicorn.Config(build_app(state, public_url), host=host, port=port, log_level="warning",
                            ws_max_size=64 * 1024, ws_ping_interval=5, ws_ping_timeout=10)
    uvicorn.Server(config).run()
