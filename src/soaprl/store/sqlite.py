"""Open an SQLite file that many processes write at once (results of ``train`` and sweeps).

SQLite's busy timeout does not cover every wait: switching a new file to WAL needs an
exclusive lock, and when two connections that each hold a shared lock both want it, SQLite
answers one of them "database is locked" at once instead of waiting (it would deadlock).
Setting a file up is therefore retried as a whole until a deadline.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

BUSY_TIMEOUT_S = 60.0
"""How long a writer waits for another one before giving up."""

T = TypeVar("T")


#: The first 16 bytes of every SQLite database file.
SQLITE_MAGIC = b"SQLite format 3\x00"


def is_sqlite(path: Path, what: str) -> bool:
    """Whether the file at ``path`` starts like an SQLite database (empty: False).

    A missing file, a directory or an unreadable one is a one-line error naming ``what``
    the caller expected there.
    """
    from soaprl.errors import SoaprlError

    if not path.exists():
        raise SoaprlError(f"{path}: no such {what}")
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory, not a {what}")
    from soaprl.paths import special_kind

    special = special_kind(path)
    if special:  # /dev/zero reads as an endless "empty" file, a FIFO blocks the reader
        raise SoaprlError(f"{path}: is {special}, not a {what}")
    try:
        with path.open("rb") as fh:
            return fh.read(len(SQLITE_MAGIC)) == SQLITE_MAGIC
    except OSError as exc:
        raise SoaprlError(f"{path}: cannot read it ({exc.strerror})") from None


#: What each soaprl SQLite file calls itself (its meta table's ``kind``), in words.
KINDS = {"soaprl-session": "a soaprl session file", "soaprl-results": "a soaprl results file",
         "soaprl-study": "a soaprl study store"}


def sqlite_kind(path: Path) -> str | None:
    """The ``kind`` an existing SQLite file records in its meta table (``""``: it records
    none, another program's file), or None when the file is not SQLite (or empty). Reads
    without writing anything, beside the file included."""
    if not is_sqlite(path, "file"):
        return None
    try:
        conn = connect_readonly(path)
    except sqlite3.Error:
        return ""
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        row = None
        if "meta" in tables:
            row = conn.execute("SELECT value FROM meta WHERE key = 'kind'").fetchone()
    except (sqlite3.Error, UnicodeDecodeError):
        return ""
    finally:
        conn.close()
    if row is None or not isinstance(row[0], str):
        return ""
    import json

    try:
        value = json.loads(row[0])  # sessions and study stores keep JSON, results plain text
    except ValueError:
        value = row[0]
    return value if isinstance(value, str) else ""


def refuse_other_kind(path: Path, kind: str, what: str) -> None:
    """Refuse an existing, non-empty file at ``path`` that is not an SQLite file of ``kind``
    (a session, a results file, another program's SQLite, any other file), naming what it is.
    Run after `soaprl.paths.check_output`, for a store a command continues."""
    from soaprl.errors import SoaprlError

    if not path.is_file() or path.stat().st_size == 0:
        return
    found = sqlite_kind(path)
    if found != kind:
        it = "not an SQLite file" if found is None else KINDS.get(found, "another program's SQLite file")
        raise SoaprlError(f"{path}: is {it}, not {KINDS.get(kind, kind)}; give the {what} its own file")


def _is_busy(exc: sqlite3.OperationalError) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


def retry_busy(action: Callable[[], T], timeout_s: float = BUSY_TIMEOUT_S) -> T:
    """Run ``action`` again after "database is locked" until ``timeout_s`` has passed."""
    deadline = time.monotonic() + timeout_s
    pause = 0.005
    while True:
        try:
            return action()
        except sqlite3.OperationalError as exc:
            if not _is_busy(exc) or time.monotonic() + pause > deadline:
                raise
        time.sleep(pause)
        pause = min(pause * 2, 0.25)


def connect_shared(path: Path, timeout_s: float = BUSY_TIMEOUT_S) -> sqlite3.Connection:
    """Connect in autocommit mode with a busy timeout and the WAL journal."""
    conn = sqlite3.connect(path, timeout=timeout_s, isolation_level=None)
    try:
        conn.execute(f"PRAGMA busy_timeout = {int(timeout_s * 1000)}")
        retry_busy(lambda: conn.execute("PRAGMA journal_mode = WAL").fetchone(), timeout_s)
        conn.execute("PRAGMA synchronous = NORMAL")
    except BaseException:
        conn.close()
        raise
    return conn


def connect_readonly(path: Path) -> sqlite3.Connection:
    """Open an SQLite file to read it without writing anything, beside it included.

    A file in WAL mode (or one whose header says so after a flipped byte) opened read-only
    makes SQLite create its ``-wal`` and ``-shm`` files when they are missing; with neither a
    ``-wal`` nor a ``-journal`` there is nothing beyond the main file to read, so it is opened
    ``immutable`` (no locks, no shared memory). With a ``-wal`` (a live writer, or one killed
    mid-write) it is read through it, read-only. With a ``-journal`` it is opened read-only,
    not immutable, so SQLite sees the journal: a hot one (a writer that crashed mid-write,
    whose half-written pages are in the main file) needs a write to roll it back, and the
    file is refused with one line saying how to recover it (`unrecovered`) instead of being
    read in its half-written state.
    """
    import urllib.parse

    path = Path(path)
    # Quoted: a path may hold '?', '#' or '%', which a URI would read as its own syntax.
    uri = f"file:{urllib.parse.quote(str(path.resolve()))}?mode=ro"
    journal = path.with_name(path.name + "-journal").exists()
    if not journal and not path.with_name(path.name + "-wal").exists():
        uri += "&immutable=1"
    conn = sqlite3.connect(uri, uri=True)
    if journal:
        try:
            conn.execute("SELECT COUNT(*) FROM sqlite_master").fetchone()
        except sqlite3.OperationalError as exc:
            conn.close()
            if "readonly" in str(exc) or "read-only" in str(exc):
                raise unrecovered(path) from None
            raise
        except BaseException:
            conn.close()
            raise
    return conn


def unrecovered(path: Path) -> Exception:
    """The one-line error for a file beside a hot ``-journal``: a crash left it half-written."""
    from soaprl.errors import SoaprlError

    return SoaprlError(
        f"{path}: a crash left a write to it unfinished ({path.name}-journal beside it) and it is "
        "not recovered yet; soaprl reads without writing, so recover it first (on a copy if you "
        "like) by opening it once for writing: python3 -c \"import sqlite3,sys; "
        "sqlite3.connect(sys.argv[1]).execute('PRAGMA quick_check')\" FILE, which rolls the "
        "unfinished write back")


#: What sqlite_master lists: (type, name, table) of every table, index, view and trigger.
SchemaObject = tuple[str, str, str]


def schema_objects(ddl: str) -> frozenset[SchemaObject]:
    """The objects a file built by ``ddl`` holds (its automatic indexes included).

    Built in memory from the DDL itself, so a schema that gains a table (a new version)
    is allowed it here without a second list of names to keep in step.
    """
    conn = sqlite3.connect(":memory:")
    try:
        conn.executescript(ddl)
        return frozenset(file_objects(conn))
    finally:
        conn.close()


def file_objects(conn: sqlite3.Connection) -> set[SchemaObject]:
    """Every object in an open file's sqlite_master."""
    return {(str(t), str(n), str(tb))
            for t, n, tb in conn.execute("SELECT type, name, tbl_name FROM sqlite_master")}


def refuse_code(path: Path, conn: sqlite3.Connection, allowed: frozenset[SchemaObject],
                what: str) -> None:
    """Refuse a file holding any object its schema does not (a trigger, a view, a table or an
    index of its own): a soaprl file is only data, and SQLite runs a trigger or a view's query
    when the file is written or read. The one-line error names the first such object."""
    from soaprl.errors import SoaprlError

    try:
        extra = sorted(file_objects(conn) - allowed)
    except (sqlite3.DatabaseError, UnicodeDecodeError) as exc:  # a flipped byte in the schema
        raise SoaprlError(f"{path}: the {what}'s schema (sqlite_master) is unreadable ({exc}); the "
                          "file was changed after it was written (restore it from a copy)") from None
    if not extra:
        return
    kind, name, table = extra[0]
    on = f" on table {table!r}" if kind in ("trigger", "index") else ""
    more = f" (and {len(extra) - 1} more object(s))" if len(extra) > 1 else ""
    raise SoaprlError(
        f"{path}: holds {kind} {name!r}{on}{more}, which no {what} has; a soaprl file is only "
        f"data and soaprl neither reads nor writes one that carries SQL of its own (drop the {kind} "
        "with SQLite, or use the file it was copied from)")
