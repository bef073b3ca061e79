"""The one results store: every finished job of ``train`` and ``reproduce``, for every task.

An SQLite file (schema version `SCHEMA_VERSION`, ``meta.kind = soaprl-results``):

- ``jobs(key, kind, payload, result, engine_version, soaprl_version, seconds, finished_at,
  checksum)``: one row per finished job. ``key`` is the SHA-256 of the payload's canonical
  JSON (`job_key`): the payload holds everything that decides the numbers (task, its
  hash, config, reward body, seed), so a rerun skips what is there. ``checksum`` is the
  SHA-256 of key, payload and result: a row whose bytes changed is reported, never read.
- ``claims(key, owner, claimed_at, heartbeat)``: jobs being computed now. Two runs on one
  file claim jobs before computing them, so no job is computed twice; a claim whose owner
  stopped refreshing it for `STALE_CLAIM_S` seconds (a killed process) is taken over.

Each row records the `soaprl.engine.ENGINE_VERSION` that computed it. A file holding
rows of another engine version is refused (numbers of two engines must not be mixed) unless
the caller asks to recompute them.

A file that is not a soaprl results file (a session, another app's database) is refused
before anything is written to it: it stays byte-identical.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import socket
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.store.sqlite import (
    connect_readonly,
    connect_shared,
    is_sqlite,
    refuse_code,
    retry_busy,
    schema_objects,
)

SCHEMA_VERSION = 2
T = TypeVar("T")
KIND = "soaprl-results"
#: A claim not refreshed for this long belongs to a process that died.
STALE_CLAIM_S = 120.0

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    key TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    payload TEXT NOT NULL,
    result TEXT NOT NULL,
    engine_version INTEGER NOT NULL,
    soaprl_version TEXT NOT NULL,
    seconds REAL NOT NULL,
    finished_at REAL NOT NULL,
    checksum TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS claims (
    key TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    claimed_at REAL NOT NULL,
    heartbeat REAL NOT NULL
);
"""


def canonical(value: Any) -> str:
    """Canonical JSON (sorted keys, no NaN): the text keys and checksums are computed on."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def job_key(payload: dict[str, Any]) -> str:
    """SHA-256 of the payload's canonical JSON: same config and seed, same key."""
    return hashlib.sha256(canonical(payload).encode()).hexdigest()


def _checksum(key: str, payload: str, result: str) -> str:
    return hashlib.sha256(f"{key}\n{payload}\n{result}".encode()).hexdigest()


def _inspect_existing(path: Path) -> None:
    """Refuse, without writing a byte, a file that is not (or not yet) a soaprl results file."""
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory, not a results file")
    if not path.exists() or path.stat().st_size == 0:
        return
    if not is_sqlite(path, "results file"):
        raise SoaprlError(f"{path} is not a soaprl results file (not SQLite)")
    try:
        conn = connect_readonly(path)  # creates no -wal/-shm beside a file it may refuse
    except sqlite3.Error as exc:
        raise SoaprlError(f"cannot read results file {path}: {exc}") from None
    try:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        kind = None
        if "meta" in tables:
            row = conn.execute("SELECT value FROM meta WHERE key = 'kind'").fetchone()
            kind = None if row is None else row[0]
        if tables and kind != KIND:
            raise SoaprlError(f"{path} is an SQLite file but not a soaprl results file")
        if tables:
            # Before a byte is written: a trigger would run on the store's own inserts.
            refuse_code(path, conn, _allowed_objects(), "soaprl results file")
    except (sqlite3.Error, UnicodeDecodeError) as exc:  # a flipped byte in text
        raise SoaprlError(f"{path} is not a readable soaprl results file ({exc})") from None
    finally:
        conn.close()


@functools.cache
def _allowed_objects() -> frozenset:
    """What sqlite_master may list in a results file: the objects `_SCHEMA` creates."""
    return schema_objects(_SCHEMA)


def _reported(method: Callable[..., T]) -> Callable[..., T]:
    """Turn SQLite's "database disk image is malformed" (a damaged file) into one line."""

    @functools.wraps(method)
    def wrapper(self: ResultsStore, *args: Any, **kwargs: Any) -> T:
        try:
            return method(self, *args, **kwargs)
        except sqlite3.OperationalError as exc:
            if "locked" in str(exc) or "busy" in str(exc):
                raise
            raise SoaprlError(f"{self.path}: unusable results file ({exc})") from None
        except sqlite3.DatabaseError as exc:
            raise SoaprlError(f"{self.path}: damaged results file ({exc})") from None

    return wrapper


def _dead_local_owner(owner: str) -> bool:
    """Whether a claim's owner (``host:pid:id``) is a process of this host that has ended."""
    host, _, rest = owner.partition(":")
    pid_text = rest.partition(":")[0]
    if host != socket.gethostname() or not pid_text.isdecimal():
        return False
    try:
        os.kill(int(pid_text), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, someone else's
        return False
    return False


class ResultsStore:
    """Finished jobs (teaching stages, RL runs) of any task in one SQLite file."""

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        from soaprl._version import __version__
        from soaprl.engine import ENGINE_VERSION

        self.path = Path(path)
        self.version = __version__
        self.engine_version = ENGINE_VERSION
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{id(self):x}"
        _inspect_existing(self.path)
        if not create and not self.path.exists():
            raise SoaprlError(f"{self.path}: no such results file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = connect_shared(self.path)
        except (OSError, sqlite3.Error) as exc:
            raise SoaprlError(f"cannot use results file {self.path}: {exc}") from None
        try:
            retry_busy(self._set_up)
            found = self._meta("schema_version")
            refuse_newer(self.path, "results schema", found, SCHEMA_VERSION)
            if int(found) < SCHEMA_VERSION:
                raise SoaprlError(f"{self.path}: results schema {found} is older than {SCHEMA_VERSION}; "
                                  "use a fresh results file")
        except (OSError, sqlite3.Error) as exc:
            self.close()
            raise SoaprlError(f"cannot use results file {self.path}: {exc}") from None
        except BaseException:
            self.close()
            raise

    def _set_up(self) -> None:
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    self._conn.execute(statement)
            self._conn.executemany(
                "INSERT OR IGNORE INTO meta (key, value) VALUES (?, ?)",
                [("schema_version", str(SCHEMA_VERSION)), ("kind", KIND), ("created_by", self.version)],
            )
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise

    def _meta(self, key: str) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release this store's claims and close the file."""
        conn = getattr(self, "_conn", None)
        if conn is None:
            return
        for stop, thread in getattr(self, "_beats", []):
            stop.set()
            thread.join(timeout=5.0)
        self._beats = []
        try:
            conn.execute("DELETE FROM claims WHERE owner = ?", (self.owner,))
        except sqlite3.Error:
            pass
        conn.close()
        self._conn = None

    # --- reading ------------------------------------------------------------------------

    @_reported
    def done_keys(self) -> set[str]:
        """Keys of every finished job."""
        return {k for (k,) in self._conn.execute("SELECT key FROM jobs")}

    @_reported
    def other_engine_keys(self, keys: set[str]) -> set[str]:
        """Of ``keys``, those stored by another engine version."""
        rows = self._conn.execute("SELECT key, engine_version FROM jobs").fetchall()
        return {k for k, v in rows if k in keys and int(v) != self.engine_version}

    @_reported
    def get(self, key: str) -> dict[str, Any] | None:
        """The result of a finished job (checked against its checksum), or None."""
        row = self._conn.execute(
            "SELECT payload, result, checksum FROM jobs WHERE key = ?", (key,)).fetchone()
        if row is None:
            return None
        payload, result, checksum = row
        if _checksum(key, payload, result) != checksum:
            raise SoaprlError(f"{self.path}: the stored row of job {key[:12]} is corrupt (checksum)")
        try:
            return json.loads(result)
        except json.JSONDecodeError:
            raise SoaprlError(f"{self.path}: the stored row of job {key[:12]} is corrupt") from None

    @_reported
    def rows(self, kind: str | None = None) -> list[dict[str, Any]]:
        """Every finished job (optionally of one kind) with payload and result, checked."""
        query = "SELECT key, kind, payload, engine_version, soaprl_version, seconds FROM jobs"
        args: tuple = ()
        if kind is not None:
            query += " WHERE kind = ?"
            args = (kind,)
        out = []
        for key, k, payload, engine, version, seconds in self._conn.execute(query, args).fetchall():
            out.append({"key": key, "kind": k, "payload": json.loads(payload), "result": self.get(key),
                        "engine_version": engine, "soaprl_version": version, "seconds": seconds})
        return out

    @_reported
    def seconds(self, keys: set[str]) -> float:
        """Compute seconds recorded for the given finished jobs."""
        rows = self._conn.execute("SELECT key, seconds FROM jobs").fetchall()
        return float(sum(sec for key, sec in rows if key in keys))

    # --- writing ------------------------------------------------------------------------

    @_reported
    def put(self, key: str, kind: str, payload: dict[str, Any], result: dict[str, Any],
            seconds: float, *, replace: bool = False) -> None:
        """Record a finished job (a no-op if another writer recorded it first) and drop its claim."""
        ptext, rtext = canonical(payload), canonical(result)
        verb = "INSERT OR REPLACE" if replace else "INSERT OR IGNORE"
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.execute(
                f"{verb} INTO jobs VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (key, kind, ptext, rtext, self.engine_version, self.version, float(seconds), time.time(),
                 _checksum(key, ptext, rtext)),
            )
            self._conn.execute("DELETE FROM claims WHERE key = ?", (key,))
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise

    @_reported
    def claim(self, keys: list[str]) -> list[str]:
        """Claim the given unfinished jobs for this store; returns those it now owns."""
        now = time.time()
        mine = []
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._conn.execute("DELETE FROM claims WHERE heartbeat < ?", (now - STALE_CLAIM_S,))
            # A claim of a process of this host that no longer runs (kill -9) is stale at once:
            # a restarted run must not wait out the heartbeat timeout for its own dead self.
            for (owner,) in self._conn.execute("SELECT DISTINCT owner FROM claims").fetchall():
                if _dead_local_owner(owner):
                    self._conn.execute("DELETE FROM claims WHERE owner = ?", (owner,))
            done = self.done_keys()
            for key in keys:
                if key in done:
                    continue
                cur = self._conn.execute(
                    "INSERT OR IGNORE INTO claims VALUES (?, ?, ?, ?)", (key, self.owner, now, now))
                if cur.rowcount == 1:
                    mine.append(key)
                else:
                    (owner,) = self._conn.execute("SELECT owner FROM claims WHERE key = ?", (key,)).fetchone()
                    if owner == self.owner:
                        mine.append(key)
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise
        return mine

    def keep_claims_alive(self, every_s: float = 10.0) -> threading.Event:
        """Refresh this store's claims from a background thread until the returned event is set.

        A long job finishes no row for minutes; without a heartbeat its claim would look stale.
        The thread has its own connection (SQLite connections stay in their thread).
        """
        stop = threading.Event()

        def beat() -> None:
            try:
                conn = connect_shared(self.path)
            except (OSError, sqlite3.Error):
                return
            try:
                while not stop.wait(every_s):
                    retry_busy(lambda: conn.execute("UPDATE claims SET heartbeat = ? WHERE owner = ?",
                                                    (time.time(), self.owner)))
            except sqlite3.Error:
                pass
            finally:
                conn.close()

        thread = threading.Thread(target=beat, name="soaprl-claims", daemon=True)
        thread.start()
        # close() ends it first: the store's own connection must be the last one closed, or
        # SQLite leaves the -wal/-shm files (an interrupted sweep).
        self._beats = [*getattr(self, "_beats", []), (stop, thread)]
        return stop

    @_reported
    def release(self, keys: list[str]) -> None:
        """Give claims back (jobs this store will not compute after all)."""
        self._conn.executemany("DELETE FROM claims WHERE key = ? AND owner = ?",
                               [(k, self.owner) for k in keys])

    @_reported
    def claimed_by_others(self, keys: set[str]) -> set[str]:
        """Of ``keys``, those another live process is computing."""
        cutoff = time.time() - STALE_CLAIM_S
        rows = self._conn.execute("SELECT key, owner, heartbeat FROM claims").fetchall()
        return {k for k, owner, beat in rows if k in keys and owner != self.owner and beat >= cutoff}


def summarize_results(path: str | Path, *, verify: bool = False) -> dict[str, Any]:
    """What a results file holds (jobs by kind, engine versions), read without changing it.

    With ``verify``, SQLite's integrity check and every row's checksum are checked too; a
    damaged row is a one-line [`SoaprlError`][soaprl.errors.SoaprlError] naming the job.
    """
    path = Path(path)
    _inspect_existing(path)
    if not path.exists() or path.stat().st_size == 0:
        raise SoaprlError(f"{path}: no such results file" if not path.exists() else f"{path}: empty file")
    try:
        conn = connect_readonly(path)
    except sqlite3.Error as exc:
        raise SoaprlError(f"cannot read results file {path}: {exc}") from None
    try:
        meta = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        refuse_newer(path, "results schema", meta.get("schema_version"), SCHEMA_VERSION)
        rows = conn.execute(
            "SELECT key, kind, payload, result, engine_version, checksum FROM jobs").fetchall()
        if verify:
            problems = [r[0] for r in conn.execute("PRAGMA integrity_check").fetchall()]
            if problems != ["ok"]:
                raise SoaprlError(f"{path}: SQLite integrity check failed ({' '.join(problems[0].split())})")
    except (sqlite3.Error, UnicodeDecodeError) as exc:  # a flipped byte in text
        raise SoaprlError(f"{path}: unreadable results file ({exc})") from None
    finally:
        conn.close()
    kinds: dict[str, int] = {}
    engines: dict[str, int] = {}
    for key, kind, payload, result, engine, checksum in rows:
        if verify and (not all(isinstance(v, str) for v in (key, payload, result, checksum))
                       or _checksum(key, payload, result) != checksum):
            raise SoaprlError(f"{path}: the stored row of job {str(key)[:12]} is corrupt (checksum)")
        kinds[str(kind)] = kinds.get(str(kind), 0) + 1
        engines[str(engine)] = engines.get(str(engine), 0) + 1
    return {"kind": "results", "path": str(path), "schema_version": meta.get("schema_version"),
            "created_by": meta.get("created_by"), "jobs": len(rows), "jobs_by_kind": kinds,
            "engine_versions": engines, "verified": verify}
