"""Crash-safe SQLite session files: every step, every episode, the run's config.

One transaction per finished episode: a kill -9 at any moment loses at most the episode in
progress. Readers open the file read-only, so inspecting never changes it. The schema is
versioned; a file of a newer version is refused, not guessed at.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.trajectory import Episode, Session

SESSION_SCHEMA_VERSION = 1
SESSION_KIND = "soaprl-session"
SQLITE_MAGIC = b"SQLite format 3\x00"

_SCHEMA = """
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
    finished_at REAL NOT NULL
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


def _dumps(value: Any) -> str:
    # repr-based JSON floats round-trip float64 exactly.
    return json.dumps(value, allow_nan=False)


class SessionWriter:
    """Appends finished episodes to a session file, one transaction each."""

    def __init__(self, path: Path, conn: sqlite3.Connection, next_index: int) -> None:
        self.path = path
        self._conn = conn
        self.next_index = next_index

    @classmethod
    def create(cls, path: str | Path, meta: dict[str, Any]) -> SessionWriter:
        """Start a new session file; refuses to overwrite an existing one."""
        from soaprl._version import __version__

        path = Path(path)
        if path.exists():
            raise SoaprlError(f"{path} already exists; choose another --session or --resume it")
        header = {
            "kind": SESSION_KIND,
            "schema_version": SESSION_SCHEMA_VERSION,
            "soaprl_version": __version__,
            "created": time.time(),
        }
        # Build the file under a temporary name and rename it: a session file either has
        # its schema and meta or does not exist.
        tmp = path.with_name(f".{path.name}.creating")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp.unlink(missing_ok=True)
            conn = sqlite3.connect(tmp, isolation_level=None)
            conn.executescript(_SCHEMA)
            conn.execute("BEGIN")
            conn.executemany(
                "INSERT INTO meta VALUES (?, ?)",
                [(k, _dumps(v)) for k, v in {**header, **meta}.items()],
            )
            conn.execute("COMMIT")
            conn.close()
            os.replace(tmp, path)
            conn = sqlite3.connect(path, isolation_level=None)
        except (OSError, sqlite3.Error) as exc:
            raise SoaprlError(f"cannot create session file {path}: {exc}") from None
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=NORMAL")
        return cls(path, conn, 0)

    @classmethod
    def append_to(cls, path: str | Path) -> SessionWriter:
        """Open an existing session to continue it (``--resume``)."""
        path = Path(path)
        _check_file(path)
        conn = sqlite3.connect(path, isolation_level=None)
        conn.execute("PRAGMA journal_mode=WAL")
        (count,) = conn.execute("SELECT COUNT(*) FROM episodes").fetchone()
        return cls(path, conn, int(count))

    def append(self, episode: Episode, w: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> None:
        """Record a finished episode with the SOAP weights and models after it."""
        if episode.index != self.next_index:
            raise SoaprlError(f"episode {episode.index} out of order (next is {self.next_index})")
        rows: Iterable[tuple] = (
            (episode.index, t, _dumps(s.tolist()), _dumps(a.tolist()), _dumps(h.tolist()))
            for t, (s, a, h) in enumerate(
                zip(episode.states, episode.actions, episode.corrections, strict=True)
            )
        )
        try:
            self._conn.execute("BEGIN IMMEDIATE")
            self._conn.executemany("INSERT INTO steps VALUES (?, ?, ?, ?, ?)", rows)
            self._conn.execute(
                "INSERT INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    episode.index,
                    episode.length,
                    float(episode.baseline_return),
                    int(episode.terminated),
                    int(episode.preference),
                    int(episode.green_light),
                    episode.n_corrections,
                    _dumps(episode.extra),
                    _dumps(np.asarray(w).tolist()),
                    _dumps(np.asarray(theta).tolist()),
                    _dumps(np.asarray(psi).tolist()),
                    time.time(),
                ),
            )
            self._conn.execute("COMMIT")
        except (sqlite3.Error, ValueError) as exc:
            self._conn.execute("ROLLBACK")
            raise SoaprlError(f"could not record episode {episode.index} in {self.path}: {exc}") from None
        self.next_index += 1

    def close(self) -> None:
        """Close the file, leaving it as one self-contained file (no -wal/-shm beside it)."""
        try:
            self._conn.execute("PRAGMA journal_mode=DELETE")
        except sqlite3.Error:
            pass  # another reader holds it open; the WAL stays valid and is merged later
        self._conn.close()


def _check_file(path: Path) -> None:
    if not path.exists():
        raise SoaprlError(f"{path}: no such session file")
    if path.is_dir():
        raise SoaprlError(f"{path} is a directory, not a session file")
    with path.open("rb") as fh:
        head = fh.read(len(SQLITE_MAGIC))
    if head != SQLITE_MAGIC:
        raise SoaprlError(f"{path} is not a soaprl session (not an SQLite file)")


def _connect_readonly(path: Path) -> sqlite3.Connection:
    _check_file(path)
    # Read-only but not immutable: a live writer's WAL is still seen.
    return sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True)


def read_meta(path: str | Path) -> dict[str, Any]:
    """The session's meta table (config, seed, versions), checked for kind and schema."""
    path = Path(path)
    conn = _connect_readonly(path)
    try:
        rows = conn.execute("SELECT key, value FROM meta").fetchall()
        meta = {k: json.loads(v) for k, v in rows}
    except sqlite3.DatabaseError as exc:
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    finally:
        conn.close()
    if meta.get("kind") != SESSION_KIND:
        raise SoaprlError(f"{path} is not a soaprl session file")
    refuse_newer(path, "session schema", meta.get("schema_version"), SESSION_SCHEMA_VERSION)
    return meta


def read_session(path: str | Path, *, with_steps: bool = True) -> Session:
    """Read a session file into a typed :class:`Session` (finished episodes only)."""
    path = Path(path)
    meta = read_meta(path)
    conn = _connect_readonly(path)
    try:
        ep_rows = conn.execute(
            "SELECT idx, length, baseline_return, terminated, preference, green_light, extra, "
            "w, theta, psi FROM episodes ORDER BY idx"
        ).fetchall()
        episodes, weights = [], []
        digest = hashlib.sha256()
        for idx, length, ret, term, pref, green, extra, w, _theta, _psi in ep_rows:
            if with_steps:
                steps = conn.execute(
                    "SELECT state, action, h FROM steps WHERE episode = ? ORDER BY t", (idx,)
                ).fetchall()
                if len(steps) != length:
                    raise SoaprlError(f"{path}: episode {idx} has {len(steps)} of {length} steps")
                states = np.array([json.loads(s) for s, _, _ in steps], dtype=np.float64)
                actions = np.array([json.loads(a) for _, a, _ in steps], dtype=np.float64)
                hs = np.array([json.loads(h) for _, _, h in steps], dtype=np.int8)
            else:
                states = np.zeros((0, meta.get("state_size", 0)))
                actions = np.zeros((0, meta.get("action_dim", 1)))
                hs = np.zeros((0, meta.get("action_dim", 1)), dtype=np.int8)
            states = states.reshape(length if with_steps else 0, -1) if states.size else states
            ep = Episode(
                index=int(idx),
                states=states,
                actions=actions,
                corrections=hs,
                baseline_return=float(ret),
                terminated=bool(term),
                preference=int(pref),
                green_light=bool(green),
                extra=json.loads(extra),
            )
            episodes.append(ep)
            weights.append(np.asarray(json.loads(w), dtype=np.float64))
            for arr in (states, actions, hs):
                digest.update(np.ascontiguousarray(arr).tobytes())
            digest.update(f"{idx}:{pref}:{ret}".encode())
        last = ep_rows[-1] if ep_rows else None
    except sqlite3.DatabaseError as exc:
        raise SoaprlError(f"{path}: unreadable session file ({exc})") from None
    finally:
        conn.close()
    if with_steps:
        for ep in episodes:
            if ep.length and not np.all(np.isfinite(ep.states)):
                raise SoaprlError(f"{path}: episode {ep.index} holds NaN or inf states")
    return Session(
        task=str(meta.get("task", "")),
        episodes=tuple(episodes),
        weights=tuple(weights),
        w_init=np.asarray(meta.get("w_init", []), dtype=np.float64),
        soap_alpha=float(meta.get("soap_alpha", 1.0)),
        policy_theta=None if last is None else np.asarray(json.loads(last[8]), dtype=np.float64),
        psi=None if last is None else np.asarray(json.loads(last[9]), dtype=np.float64),
        config=meta,
        content_hash=digest.hexdigest(),
        path=str(path),
    )
