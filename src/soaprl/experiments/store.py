"""The sweep's results file: one row per finished job, keyed by a hash of its payload.

A sweep that is killed and restarted skips every key already present; two sweeps writing
the same file at once are safe (WAL, busy timeout, one short transaction per row, and
INSERT OR IGNORE so the first writer of a key wins; both computed the same numbers anyway).
"""

from __future__ import annotations

import hashlib
import json
import sqlite3
import time
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.store.sqlite import connect_shared, retry_busy

SWEEP_SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS jobs (
    key TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    payload TEXT NOT NULL,
    result TEXT NOT NULL,
    soaprl_version TEXT NOT NULL,
    seconds REAL NOT NULL,
    finished_at REAL NOT NULL
);
"""


def job_key(payload: dict[str, Any]) -> str:
    """SHA-256 of the payload's canonical JSON: same config and seed, same key."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


class SweepStore:
    """Finished jobs of one or more sweeps in an SQLite file."""

    def __init__(self, path: str | Path) -> None:
        from soaprl import __version__

        self.path = Path(path)
        self.version = __version__
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._conn = connect_shared(self.path)
            retry_busy(self._set_up)
            (found,) = self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except (OSError, sqlite3.Error) as exc:
            raise SoaprlError(f"cannot use results file {self.path}: {exc}") from None
        try:
            refuse_newer(self.path, "results schema", found, SWEEP_SCHEMA_VERSION)
        except SoaprlError:
            self.close()
            raise

    def _set_up(self) -> None:
        self._conn.executescript(_SCHEMA)
        self._conn.execute(
            "INSERT OR IGNORE INTO meta VALUES ('schema_version', ?)", (str(SWEEP_SCHEMA_VERSION),)
        )

    def done_keys(self) -> set[str]:
        """Keys of every finished job."""
        return {k for (k,) in self._conn.execute("SELECT key FROM jobs")}

    def get(self, key: str) -> dict[str, Any] | None:
        """The result of a finished job, or None."""
        row = self._conn.execute("SELECT result FROM jobs WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def seconds(self, keys: set[str]) -> float:
        """Compute seconds recorded for the given finished jobs."""
        rows = self._conn.execute("SELECT key, seconds FROM jobs").fetchall()
        return float(sum(sec for key, sec in rows if key in keys))

    def put(
        self, key: str, kind: str, payload: dict[str, Any], result: dict[str, Any], seconds: float
    ) -> None:
        """Record a finished job (a no-op if another writer recorded it first)."""
        self._conn.execute(
            "INSERT OR IGNORE INTO jobs VALUES (?, ?, ?, ?, ?, ?, ?)",
            (key, kind, json.dumps(payload, sort_keys=True), json.dumps(result, allow_nan=False),
             self.version, seconds, time.time()),
        )

    def close(self) -> None:
        """Close the file."""
        self._conn.close()
