"""Crash-safe SQLite session files: every step, every episode, the run's config.

One transaction per finished episode: a kill -9 at any moment loses at most the episode in
progress. Readers open the file read-only, so inspecting never changes it. The schema is
versioned; a file of a newer version is refused, not guessed at.

Recorded data is verified, not trusted (schema 2): every episode row carries the SHA-256 of
its own fields (``checksum``) and of its steps' texts (``steps_checksum``), and the meta
table a ``meta_checksum`` over its other rows. A flipped byte is reported as corruption
naming the episode (or the metadata), never read back as data. Files of schema 1 (no
checksums) are still read, with every value checked for its type instead.

Schema 3 commits an episode when its steps end and records the teacher's answers to it (the
preference, the green light) as rows of their own in ``answers``, each with the SOAP weights
after it and its own checksum: closing a window or a browser tab at a question loses no
finished episode. An episode whose answers are not all given yet is the session's
``pending`` episode: readers leave it out of ``episodes`` (nothing has judged it), and a
resumed session asks its questions first. Schema 2 files (the answers in the episode rows)
are still read and continued in their own format.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.paths import new_file_mode
from soaprl.store.sqlite import SchemaObject, connect_readonly, is_sqlite, refuse_code, schema_objects
from soaprl.trajectory import Episode, Session

SESSION_SCHEMA_VERSION = 3
SESSION_KIND = "soaprl-session"
#: The meta key holding the checksum of every other meta row.
META_CHECKSUM = "meta_checksum"
#: Kinds of other soaprl SQLite files, for a message that says what the file is instead.
OTHER_KINDS = {"soaprl-results": "a soaprl results file (of train or reproduce)"}

_SCHEMA_V2 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE episodes (
    idx INTEGER PRIMARY KEY,
    length INTEGER NOT NULL,
    baseline_return REAL NOT NULL,
    terminated INTEGER NOT NULL,
    preference INTEGER NOT NULL,
    green_light INTEGER NOT NULL,
    n_corrections INTEGER NOT NULL,
    extra TEXT NOT NULL,
    w TEXT NOT NULL,
    theta TEXT NOT NULL,
    psi TEXT NOT NULL,
    finished_at REAL NOT NULL,
    steps_checksum TEXT NOT NULL,
    checksum TEXT NOT NULL
);
CREATE TABLE steps (
    episode INTEGER NOT NULL,
    t INTEGER NOT NULL,
    state TEXT NOT NULL,
    action TEXT NOT NULL,
    h TEXT NOT NULL,
    PRIMARY KEY (episode, t)
) WITHOUT ROWID;
"""
#: Schema 3: the answers to each episode, rows of their own (the episode row's preference and
#: green_light columns are 0 there).
_ANSWERS_TABLE = """
CREATE TABLE answers (
    episode INTEGER NOT NULL,
    kind TEXT NOT NULL,
    value INTEGER NOT NULL,
    w TEXT NOT NULL,
    answered_at REAL NOT NULL,
    checksum TEXT NOT NULL,
    PRIMARY KEY (episode, kind)
) WITHOUT ROWID;
"""
_SCHEMA = _SCHEMA_V2 + _ANSWERS_TABLE
#: The answers an episode gets, in the order they are given.
ANSWER_KINDS = ("preference", "green_light")

_EPISODE_FIELDS = ("idx, length, baseline_return, terminated, preference, green_light, n_corrections, "
                   "extra, w, theta, psi, finished_at")


def _dumps(value: Any) -> str:
    # repr-based JSON floats round-trip float64 exactly.
    return json.dumps(value, allow_nan=False)


def _row_checksum(fields: tuple, steps_checksum: str) -> str:
    """SHA-256 of an episode row's values as SQLite returns them, and of its steps' checksum.

    The values are hashed as JSON of their Python types (int, float, str): a flipped byte
    that changes a value or its type (an INTEGER read back as REAL or BLOB) changes the hash.
    """
    # default=repr: a value read back as a BLOB hashes (to a mismatch) instead of failing.
    text = json.dumps([*fields, steps_checksum], default=repr)
    return hashlib.sha256(text.encode()).hexdigest()


class _StepsDigest:
    """SHA-256 over an episode's step rows (t, state, action, h texts) in order."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def add(self, t: object, state: object, action: object, h: object) -> None:
        """Add one step row (the values as stored)."""
        self._h.update(json.dumps([t, state, action, h], default=repr).encode())

    def hexdigest(self) -> str:
        """The checksum so far."""
        return self._h.hexdigest()


def _answer_checksum(fields: tuple) -> str:
    """SHA-256 of an answer row's values (episode, kind, value, w, answered_at) as stored."""
    return hashlib.sha256(json.dumps(list(fields), default=repr).encode()).hexdigest()


def _meta_checksum(rows: dict[str, str]) -> str:
    """SHA-256 of the meta rows (key and stored text) other than the checksum itself."""
    body = sorted((k, v) for k, v in rows.items() if k != META_CHECKSUM)
    return hashlib.sha256(json.dumps(body).encode()).hexdigest()


def session_temp_name(path: Path) -> str:
    """The longest name creating a session file writes beside it (SQLite's journal of the
    temporary file)."""
    return f".{path.name}.creating-journal"


class SessionWriter:
    """Appends finished episodes to a session file, one transaction each."""

    def __init__(self, path: Path, conn: sqlite3.Connection, next_index: int,
                 schema: int = SESSION_SCHEMA_VERSION, lock: int | None = None) -> None:
        self.path = path
        self._conn = conn
        #: The descriptor holding the one-writer lock (see `_lock_writer`).
        self._lock = lock
        #: Whether this writer created the file (only such a file is discarded when empty).
        self._created = False
        self.next_index = next_index
        #: Files of schema 1 have no checksum columns; episodes appended to them get none.
        self._checksums = schema >= 2
        #: Files of schema 3 keep the answers in rows of their own.
        self._answers = schema >= 3
        self._schema = schema

    @classmethod
    def create(cls, path: str | Path, meta: dict[str, Any]) -> SessionWriter:
        """Start a new session file; refuses to overwrite an existing one."""
        from soaprl._version import __version__
        from soaprl.paths import check_output

        path = Path(path)
        # A link (even a dangling one) or a device is refused, not written through. The
        # temporary file (and SQLite's journal of it) has the longest name written: check it
        # fits before any work.
        check_output(path, "session file", exist_ok=True, longest=session_temp_name(path))
        if path.exists():
            raise SoaprlError(f"{path} already exists; choose another --session or --resume it")
        header = {
            "kind": SESSION_KIND,
            "schema_version": SESSION_SCHEMA_VERSION,
            "soaprl_version": __version__,
            "created": time.time(),
        }
        rows = {k: _dumps(v) for k, v in {**header, **meta}.items()}
        rows[META_CHECKSUM] = _dumps(_meta_checksum(rows))
        # Build the file under a temporary name and rename it: a session file either has
        # its schema and meta or does not exist.
        tmp = path.with_name(f".{path.name}.creating")
        conn = None
        lock = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.unlink(missing_ok=True)
            conn = sqlite3.connect(tmp, isolation_level=None)
            conn.executescript(_SCHEMA)
            conn.execute("BEGIN")
            conn.executemany("INSERT INTO meta VALUES (?, ?)", list(rows.items()))
            conn.execute("COMMIT")
            conn.close()
            conn = None
            os.chmod(tmp, new_file_mode())
            # A hard link, not a rename: it fails if another writer created the file meanwhile
            # (a rename would replace that one's session).
            try:
                os.link(tmp, path)
                tmp.unlink()
            except FileExistsError:
                raise SoaprlError(f"{path} already exists (created meanwhile by another "
                                  "process); choose another --session") from None
            except OSError:  # a file system without hard links
                os.replace(tmp, path)
            lock = _lock_writer(path)
            conn = sqlite3.connect(path, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
        except BaseException as exc:
            # Whatever stopped it (a full disk, a Ctrl-C landing here): no temporary file is
            # left behind, and only a file system's or SQLite's error becomes this one line.
            if conn is not None:
                conn.close()
            if lock is not None:
                os.close(lock)
            tmp.unlink(missing_ok=True)
            tmp.with_name(session_temp_name(path)).unlink(missing_ok=True)
            if not isinstance(exc, OSError | sqlite3.Error):
                raise
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise SoaprlError(f"cannot create session file {path}: {reason}") from None
        writer = cls(path, conn, 0, schema=SESSION_SCHEMA_VERSION, lock=lock)
        writer._created = True
        return writer

    @classmethod
    def append_to(cls, path: str | Path) -> SessionWriter:
        """Open an existing session to continue it (``--resume``)."""
        path = Path(path)
        meta = read_meta(path)
        lock = _lock_writer(path)
        try:
            conn = sqlite3.connect(path, isolation_level=None)
            conn.execute("PRAGMA journal_mode=WAL")
            (count,) = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()
        except sqlite3.Error as exc:
            os.close(lock)
            raise SoaprlError(f"cannot continue session file {path}: {exc}") from None
        return cls(path, conn, int(count), int(meta["schema_version"]), lock=lock)

    def record_meta(self, key: str, value: Any) -> None:
        """Set one meta row (e.g. what a ``--resume`` changed) and refresh the meta checksum."""
        try:
            self._conn.execute("BEGIN IMMEDIATE")
            self._conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)", (key, _dumps(value)))
            if self._checksums:
                rows = dict(self._conn.execute("SELECT key, value FROM meta").fetchall())
                self._conn.execute("INSERT OR REPLACE INTO meta VALUES (?, ?)",
                                   (META_CHECKSUM, _dumps(_meta_checksum(rows))))
            self._conn.execute("COMMIT")
        except sqlite3.Error as exc:
            self._conn.execute("ROLLBACK")
            raise SoaprlError(f"could not record {key} in {self.path}: {exc}") from None

    @property
    def records_answers(self) -> bool:
        """The file keeps answers as rows of their own (schema 3): an episode can be committed
        when its steps end, before its answers."""
        return self._answers

    def append(self, episode: Episode, w: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> None:
        """Record a finished, answered episode with the SOAP weights and models after it
        (one transaction: its steps, its row and, in schema 3, its two answers)."""
        self._transaction(episode.index, lambda: self._insert_episode(episode, w, theta, psi, answered=True))
        self.next_index += 1

    def append_steps(self, episode: Episode, w: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> None:
        """Commit an episode whose steps ended, before its answers (schema 3): its steps, the
        SOAP weights it was taught under, the policy and human model after it."""
        if not self._answers:
            raise SoaprlError(f"{self.path}: a schema {self._schema} session records an episode with "
                              "its answers (append)")
        self._transaction(episode.index, lambda: self._insert_episode(episode, w, theta, psi, answered=False))
        self.next_index += 1

    def answer(self, index: int, kind: str, value: int, w: np.ndarray) -> None:
        """Record the answer ``kind`` (preference, green_light) to committed episode ``index``,
        with the SOAP weights after it (schema 3; one transaction)."""
        if not self._answers or index >= self.next_index:
            raise SoaprlError(f"{self.path}: no committed episode {index} to answer")
        self._transaction(index, lambda: self._insert_answer(index, kind, value, w))

    def _transaction(self, index: int, body: Callable[[], None]) -> None:
        try:
            self._conn.execute("BEGIN IMMEDIATE")
            body()
            self._conn.execute("COMMIT")
        except sqlite3.Error as exc:
            self._conn.execute("ROLLBACK")
            raise SoaprlError(f"could not record episode {index} in {self.path}: {exc}") from None

    def _insert_answer(self, index: int, kind: str, value: int, w: np.ndarray) -> None:
        if kind not in ANSWER_KINDS:
            raise SoaprlError(f"unknown answer {kind!r}; one of {', '.join(ANSWER_KINDS)}")
        fields = (int(index), kind, int(value), _dumps(np.asarray(w).tolist()), time.time())
        self._conn.execute("INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?)",
                           (*fields, _answer_checksum(fields)))

    def _insert_episode(self, episode: Episode, w: np.ndarray, theta: np.ndarray, psi: np.ndarray,
                        answered: bool) -> None:
        if episode.index != self.next_index:
            raise SoaprlError(f"episode {episode.index} out of order (next is {self.next_index})")
        try:
            rows = [
                (episode.index, t, _dumps(s.tolist()), _dumps(a.tolist()), _dumps(h.tolist()))
                for t, (s, a, h) in enumerate(
                    zip(episode.states, episode.actions, episode.corrections, strict=True)
                )
            ]
            fields = (
                episode.index,
                episode.length,
                float(episode.baseline_return),
                int(episode.terminated),
                0 if self._answers else int(episode.preference),
                0 if self._answers else int(episode.green_light),
                episode.n_corrections,
                _dumps(episode.extra),
                _dumps(np.asarray(w).tolist()),
                _dumps(np.asarray(theta).tolist()),
                _dumps(np.asarray(psi).tolist()),
                time.time(),
            )
        except ValueError as exc:
            raise SoaprlError(f"could not record episode {episode.index} in {self.path}: {exc}") from None
        digest = _StepsDigest()
        for row in rows:
            digest.add(*row[1:])
        steps_sum = digest.hexdigest()
        self._conn.executemany("INSERT INTO steps VALUES (?, ?, ?, ?, ?)", rows)
        if self._checksums:
            self._conn.execute(
                f"INSERT INTO episodes ({_EPISODE_FIELDS}, steps_checksum, checksum) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (*fields, steps_sum, _row_checksum(fields, steps_sum)),
            )
        else:
            self._conn.execute(
                f"INSERT INTO episodes ({_EPISODE_FIELDS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                fields,
            )
        if self._answers and answered:
            self._insert_answer(episode.index, "preference", episode.preference, w)
            self._insert_answer(episode.index, "green_light", int(episode.green_light), w)

    def close(self, *, discard_empty: bool = False) -> None:
        """Close the file, leaving it as one self-contained file (no -wal/-shm beside it).

        ``discard_empty`` (teaching failed or was interrupted): a session this writer created
        that holds no episode is removed, so it neither blocks ``--session`` nor says more was
        kept than was.
        """
        if self._conn is None:
            return  # already closed
        try:
            self._conn.execute("PRAGMA journal_mode=DELETE")
        except sqlite3.Error:
            pass  # another reader holds it open; the WAL stays valid and is merged later
        self._conn.close()
        self._conn = None
        if self._lock is not None:
            # After SQLite's connection: closing a descriptor of the file drops the process's
            # POSIX locks on it, which SQLite's own locking relies on.
            os.close(self._lock)
            self._lock = None
        if discard_empty and self._created and self.next_index == 0:
            for leftover in (self.path, self.path.with_name(self.path.name + "-wal"),
                             self.path.with_name(self.path.name + "-shm")):
                leftover.unlink(missing_ok=True)


def _lock_writer(path: Path) -> int:
    """Take the session's one-writer lock: an exclusive ``flock`` on the file itself.

    Two ``teach --resume`` of one session would both teach and then collide on an episode
    number; the second is refused here, before teaching, naming the reason. ``flock`` locks
    are independent of SQLite's POSIX locks, leave no file beside the session, and go away
    with the process (a kill -9 leaves no stale lock).
    """
    import errno

    try:
        import fcntl
    except ImportError:  # not a POSIX system: no lock (the rest works the same)
        fcntl = None  # type: ignore[assignment]
    if path.is_symlink():
        raise SoaprlError(f"{path}: is a symbolic link; soaprl never writes through one: give the "
                          "session's real path")
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise SoaprlError(f"cannot open session file {path}: {exc.strerror}") from None
    if fcntl is None:
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
            return fd  # a file system without flock (some network mounts): teach unlocked
        os.close(fd)
        raise SoaprlError(f"{path}: another process is teaching into this session now (it holds "
                          "the session's lock); wait for it to finish or stop it, then resume") from None
    return fd




def _check_file(path: Path) -> None:
    if not is_sqlite(path, "session file"):
        raise SoaprlError(f"{path} is not a soaprl session (not an SQLite file)")


def _connect_readonly(path: Path) -> sqlite3.Connection:
    _check_file(path)
    # Read-only; a live writer's WAL is still seen, and nothing is created beside the file.
    try:
        return connect_readonly(path)
    except sqlite3.Error as exc:
        raise SoaprlError(f"{path}: cannot open it ({exc})") from None


def _corrupt(path: Path, where: str, why: object = "") -> SoaprlError:
    detail = f" ({why})" if why else ""
    return SoaprlError(f"{path}: {where} is corrupt{detail}; the file was changed after it was "
                       "written (restore it from a copy)")


def _read_meta_rows(path: Path, conn: sqlite3.Connection) -> dict[str, str]:
    """The meta table's raw rows; refuses a file that is not a soaprl session."""
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    if "meta" not in tables:
        raise SoaprlError(f"{path} is an SQLite file but not a soaprl session file")
    try:
        rows = conn.execute("SELECT key, value FROM meta").fetchall()
    except sqlite3.DatabaseError as exc:
        if "no such column" in str(exc):
            raise SoaprlError(f"{path} is an SQLite file but not a soaprl session file") from None
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    raw = {}
    for key, value in rows:
        if not isinstance(key, str) or not isinstance(value, str):
            raise _corrupt(path, "the session's metadata", f"a {type(value).__name__} value")
        raw[key] = value
    kind = raw.get("kind")
    try:
        kind = json.loads(kind) if kind is not None else None
    except json.JSONDecodeError:
        pass  # other apps and the results store keep plain text here
    if kind != SESSION_KIND:
        if kind in OTHER_KINDS:
            raise SoaprlError(f"{path} is {OTHER_KINDS[kind]}, not a session file")
        if "schema_version" in raw and "episodes" in tables and isinstance(kind, str) and \
                kind.startswith("soaprl-sess"):
            raise _corrupt(path, "the session's metadata", "its kind")
        raise SoaprlError(f"{path} is an SQLite file but not a soaprl session file")
    _refuse_weaker_claim(path, conn, raw)
    version = _claimed_version(raw)
    if isinstance(version, int) and not isinstance(version, bool) and version <= SESSION_SCHEMA_VERSION:
        # A newer file may hold more: it is refused as newer by `_parse_meta`, saying so.
        refuse_code(path, conn, _allowed_objects(version), f"soaprl session file of schema {version}")
    return raw


def _claimed_version(raw: dict[str, str]) -> object:
    try:
        return json.loads(raw.get("schema_version", "null"))
    except json.JSONDecodeError:
        return raw.get("schema_version")


@functools.cache
def _allowed_objects(version: int) -> frozenset[SchemaObject]:
    """What sqlite_master may list in a session of schema ``version``: the objects that
    version's DDL creates (schemas 1 and 2: `_SCHEMA_V2`, whose tables schema 1 shares; 3:
    `_SCHEMA`, which adds ``answers``). Derived from the DDL, not listed: a table a new
    version adds to `_SCHEMA` is allowed with it."""
    return schema_objects(_SCHEMA_V2 if version <= 2 else _SCHEMA)


def _refuse_weaker_claim(path: Path, conn: sqlite3.Connection, raw: dict[str, str]) -> None:
    """Verification is decided by what the file holds, not by what its metadata claims.

    A file whose metadata says schema 1 (no checksums) but which holds schema 2's checksums
    (the meta checksum row, or the episodes' checksum columns) was edited: the claim would
    switch verification off, so it is refused as corruption.
    """
    claimed = _claimed_version(raw)
    if isinstance(claimed, int) and not isinstance(claimed, bool) and claimed >= 3:
        return  # checked as schema 3 (or refused as newer)
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError:
        tables = set()
    if "answers" in tables:
        # Read as schema 2, the answers would be ignored and every preference read as 0.
        raise _corrupt(path, "the session's metadata", f"it claims schema {claimed!r}, but the "
                       "file holds schema 3 answers")
    if isinstance(claimed, int) and not isinstance(claimed, bool) and claimed == 2:
        return  # checked as schema 2
    try:
        columns = {r[1] for r in conn.execute("PRAGMA table_info(episodes)")}
    except sqlite3.DatabaseError:
        columns = set()
    if META_CHECKSUM in raw or {"checksum", "steps_checksum"} & columns:
        raise _corrupt(path, "the session's metadata", f"it claims schema {claimed!r}, but the "
                       "file holds schema 2 checksums")


def _parse_meta(path: Path, raw: dict[str, str]) -> dict[str, Any]:
    try:
        version = json.loads(raw.get("schema_version", "null"))
    except json.JSONDecodeError:
        version = raw.get("schema_version")
    refuse_newer(path, "session schema", version, SESSION_SCHEMA_VERSION)
    if int(version) >= 2:
        stored = raw.get(META_CHECKSUM)
        if stored is None or stored != _dumps(_meta_checksum(raw)):
            raise _corrupt(path, "the session's metadata", "checksum")
    meta: dict[str, Any] = {}
    for key, value in raw.items():
        if key == META_CHECKSUM:
            continue
        try:
            meta[key] = json.loads(value)
        except (json.JSONDecodeError, RecursionError):
            raise _corrupt(path, f"the session's metadata ({key})") from None
    _check_meta_types(path, meta)
    return meta


#: Meta keys the readers use, with the types they must have.
_META_TYPES: dict[str, tuple[type, ...]] = {
    "task": (str,), "config": (dict,), "w_init": (list,), "soap_alpha": (int, float),
    "state_size": (int,), "action_dim": (int,), "task_hash": (str, type(None)),
    "policy_features": (dict,), "reward_features": (dict,), "teacher": (str,),
}


def _check_meta_types(path: Path, meta: dict[str, Any]) -> None:
    # Schema 1 has no checksum: a changed byte can still leave valid JSON of a wrong type.
    for key, types in _META_TYPES.items():
        if key in meta and (not isinstance(meta[key], types) or isinstance(meta[key], bool)):
            raise _corrupt(path, f"the session's metadata ({key})", f"a {type(meta[key]).__name__}")


def read_meta(path: str | Path) -> dict[str, Any]:
    """The session's meta table (config, seed, versions), checked for kind, schema and checksum."""
    path = Path(path)
    conn = _connect_readonly(path)
    try:
        raw = _read_meta_rows(path, conn)
    finally:
        conn.close()
    return _parse_meta(path, raw)


def _json_array(path: Path, idx: object, text: object, what: str, dtype: type) -> np.ndarray:
    try:
        if not isinstance(text, str):
            raise TypeError(type(text).__name__)
        arr = np.asarray(json.loads(text), dtype=dtype)
    except (json.JSONDecodeError, TypeError, ValueError, OverflowError, RecursionError) as exc:
        raise _corrupt(path, f"episode {idx} ({what})", exc) from None
    return arr


def _stack(path: Path, idx: object, texts: list, what: str, dtype: type) -> np.ndarray:
    """The step rows' JSON texts of one column as one array (parsed in one go: faster)."""
    if not all(isinstance(t, str) for t in texts):
        raise _corrupt(path, f"episode {idx} ({what})", "a value that is not text")
    return _json_array(path, idx, "[" + ",".join(texts) + "]", what, dtype)


def _read_answers(path: Path, conn: sqlite3.Connection) -> dict[int, dict[str, tuple[int, str]]]:
    """Schema 3's answers, checked against their checksums: episode -> kind -> (value, w text)."""
    out: dict[int, dict[str, tuple[int, str]]] = {}
    for row in conn.execute("SELECT episode, kind, value, w, answered_at, checksum FROM answers "
                            "ORDER BY episode").fetchall():
        episode, kind, value, w, _at, checksum = row
        if _answer_checksum(row[:5]) != checksum:
            raise _corrupt(path, f"the answers to episode {episode}", "checksum")
        if (not isinstance(episode, int) or kind not in ANSWER_KINDS or not isinstance(value, int)
                or not isinstance(w, str)):
            raise _corrupt(path, f"the answers to episode {episode}", "a row")
        if (kind == "preference" and value not in (-1, 0, 1)) or (kind == "green_light"
                                                                   and value not in (0, 1)):
            raise _corrupt(path, f"the answers to episode {episode}", f"{kind} {value}")
        out.setdefault(episode, {})[kind] = (value, w)
    return out


def _iter_episodes(path: Path, conn: sqlite3.Connection, meta: dict[str, Any],
                   with_steps: bool) -> Iterator[tuple[Episode, np.ndarray, tuple, bool]]:
    """Each episode checked against its checksums, with its w (after its last answer), raw row
    and whether every answer to it was given."""
    checked = int(meta["schema_version"]) >= 2
    answers = _read_answers(path, conn) if int(meta["schema_version"]) >= 3 else None
    cols = _EPISODE_FIELDS + (", steps_checksum, checksum" if checked else "")
    ep_rows = conn.execute(f"SELECT {cols} FROM episodes ORDER BY idx").fetchall()
    if answers and max(answers) >= len(ep_rows):
        raise _corrupt(path, f"the answers to episode {max(answers)}", "no such episode")
    state_size = int(meta.get("state_size", 0))
    action_dim = int(meta.get("action_dim", 1))
    for position, row in enumerate(ep_rows):
        fields = row[:12]
        idx = fields[0]
        if checked and (not isinstance(row[12], str) or _row_checksum(fields, row[12]) != row[13]):
            raise _corrupt(path, f"episode {idx}", "checksum")
        idx, length, ret, term, pref, green, ncorr, extra, w, theta, psi, _at = fields
        if (not all(isinstance(v, int) for v in (idx, length, term, pref, green, ncorr))
                or not isinstance(ret, int | float) or idx != position or length < 0
                or pref not in (-1, 0, 1)):
            raise _corrupt(path, f"episode {position}", "its row")
        complete = True
        if answers is not None:
            given = answers.get(idx, {})
            if "green_light" in given and "preference" not in given:
                raise _corrupt(path, f"the answers to episode {idx}", "a green light without a preference")
            complete = "green_light" in given
            pref = given.get("preference", (0, w))[0]
            green = given.get("green_light", (0, w))[0]
            w = given.get("green_light", given.get("preference", (0, w)))[1]
        if with_steps:
            steps = conn.execute(
                "SELECT t, state, action, h FROM steps WHERE episode = ? ORDER BY t", (idx,)
            ).fetchall()
            if len(steps) != length:
                raise SoaprlError(f"{path}: episode {idx} has {len(steps)} of {length} steps")
            if checked:
                digest = _StepsDigest()
                for step in steps:
                    digest.add(*step)
                if digest.hexdigest() != row[12]:
                    raise _corrupt(path, f"episode {idx}", "steps checksum")
            states = _stack(path, idx, [s for _, s, _, _ in steps], "states", np.float64)
            actions = _stack(path, idx, [a for _, _, a, _ in steps], "actions", np.float64)
            hs = _stack(path, idx, [h for _, _, _, h in steps], "corrections", np.int8)
            if length and (states.ndim != 2 or actions.ndim != 2 or hs.shape != actions.shape
                           or len(states) != length):
                raise _corrupt(path, f"episode {idx}", "the shapes of its steps")
            if length and not np.all(np.isfinite(states)):
                raise SoaprlError(f"{path}: episode {idx} holds NaN or inf states")
            if not length:
                states = np.zeros((0, state_size))
                actions = np.zeros((0, action_dim))
                hs = np.zeros((0, action_dim), dtype=np.int8)
        else:
            states = np.zeros((0, state_size))
            actions = np.zeros((0, action_dim))
            hs = np.zeros((0, action_dim), dtype=np.int8)
        try:
            extra_value = json.loads(extra) if isinstance(extra, str) else None
        except (json.JSONDecodeError, RecursionError):
            extra_value = None
        if not isinstance(extra_value, dict):
            raise _corrupt(path, f"episode {idx} (extra)")
        ep = Episode(
            index=int(idx),
            states=states,
            actions=actions,
            corrections=hs,
            baseline_return=float(ret),
            terminated=bool(term),
            preference=int(pref),
            green_light=bool(green),
            extra=extra_value,
        )
        yield ep, _json_array(path, idx, w, "w", np.float64), row, complete


@dataclass(frozen=True)
class PendingEpisode:
    """A committed episode whose answers are not all given yet (schema 3): what a resumed
    session asks first."""

    episode: Episode
    """The episode (its ``preference`` is the recorded one, if ``"preference"`` is answered)."""
    w: np.ndarray
    """The SOAP weights after its last recorded answer (before any: those it was taught under)."""
    theta: np.ndarray
    """The policy after its steps (COACH moved it while it ran)."""
    psi: np.ndarray
    """The human-feedback model after its steps."""
    answered: tuple[str, ...]
    """The answers already recorded (a subset of `ANSWER_KINDS`, in order)."""


def _read(path: Path, with_steps: bool) -> tuple[Session, PendingEpisode | None]:
    conn = _connect_readonly(path)
    try:
        meta = _parse_meta(path, _read_meta_rows(path, conn))
        episodes, weights = [], []
        digest = hashlib.sha256()
        last = None
        pending = None
        for ep, w, row, complete in _iter_episodes(path, conn, meta, with_steps):
            if pending is not None:
                raise _corrupt(path, f"episode {pending.episode.index}", "unanswered, yet followed by "
                               f"episode {ep.index}")
            if not complete:
                answered = ("preference",) if conn.execute(
                    "SELECT 1 FROM answers WHERE episode = ? AND kind = 'preference'",
                    (ep.index,)).fetchone() else ()
                pending = PendingEpisode(
                    episode=ep, w=w, answered=answered,
                    theta=_json_array(path, row[0], row[9], "theta", np.float64),
                    psi=_json_array(path, row[0], row[10], "psi", np.float64))
                continue
            episodes.append(ep)
            weights.append(w)
            for arr in (ep.states, ep.actions, ep.corrections):
                digest.update(np.ascontiguousarray(arr).tobytes())
            digest.update(f"{ep.index}:{ep.preference}:{row[2]}".encode())
            last = row
    except sqlite3.DatabaseError as exc:
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    finally:
        conn.close()
    session = Session(
        task=str(meta.get("task", "")),
        episodes=tuple(episodes),
        weights=tuple(weights),
        w_init=_json_array(path, "-", _dumps(meta.get("w_init", [])), "w_init", np.float64),
        soap_alpha=float(meta.get("soap_alpha", 1.0)),
        policy_theta=None if last is None else _json_array(path, last[0], last[9], "theta", np.float64),
        psi=None if last is None else _json_array(path, last[0], last[10], "psi", np.float64),
        config=meta,
        content_hash=digest.hexdigest(),
        path=str(path),
        pending=None if pending is None else pending.episode,
    )
    return session, pending


def read_session(path: str | Path, *, with_steps: bool = True) -> Session:
    """Read a session file into a typed [`Session`][soaprl.trajectory.Session].

    ``episodes`` are the answered episodes (what every learner reads); an episode committed
    but not yet answered (schema 3: the teacher left at its question) is ``pending``.
    Every episode read is checked against its checksums (schema 2 and 3): a changed byte is a
    one-line [`SoaprlError`][soaprl.errors.SoaprlError] naming the episode, never data.
    """
    return _read(Path(path), with_steps)[0]


def read_pending(path: str | Path) -> PendingEpisode | None:
    """The session's committed episode that awaits its answers, with what resuming needs, or None."""
    return _read(Path(path), True)[1]


def verify_session(path: str | Path) -> dict[str, Any]:
    """Check a whole session file: SQLite's integrity check, the metadata and every episode.

    Returns ``{"ok": True, "episodes": n, "checksums": bool, "pending": index or None}``; any
    damage is a one-line
    [`SoaprlError`][soaprl.errors.SoaprlError] naming what is damaged.
    """
    path = Path(path)
    conn = _connect_readonly(path)
    try:
        problems = [r[0] for r in conn.execute("PRAGMA integrity_check").fetchall()]
    except sqlite3.DatabaseError as exc:
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    finally:
        conn.close()
    if problems != ["ok"]:
        raise SoaprlError(f"{path}: SQLite integrity check failed ({' '.join(problems[0].split())})")
    session = read_session(path)
    conn = _connect_readonly(path)
    try:
        (n_steps,) = conn.execute("SELECT COUNT(*) FROM steps").fetchone()
    finally:
        conn.close()
    pending = 0 if session.pending is None else session.pending.length
    if n_steps != sum(e.length for e in session.episodes) + pending:
        raise SoaprlError(f"{path}: the steps table holds rows of no recorded episode")
    return {"ok": True, "episodes": len(session.episodes),
            "checksums": int(session.config["schema_version"]) >= 2,
            "pending": None if session.pending is None else session.pending.index}
