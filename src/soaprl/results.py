"""SQLite store of learning curves: one row set per run, keyed by a hash of config + run.

Schema (version :data:`RESULTS_SCHEMA_VERSION`):

- ``meta(key, value)``: schema version and the writing package's version.
- ``configs(config_hash, config)``: each distinct :class:`TrainConfig` as canonical JSON, once.
- ``runs(key, config_hash, run_index, seed, spawn_key, scenario, reward_name, method,
  reused_policy, episodes, restarts, wall_time, final_theta, soaprl_version, created)``:
  ``final_theta`` is raw little-endian float64 bytes (no pickle).
- ``episodes(run_key, episode, steps, ret)`` and ``evals(run_key, episode, steps, ret)``.

Many processes may write one file at once: WAL journal, a busy timeout, and each run is
written in one ``BEGIN IMMEDIATE`` transaction, so a run is either fully there or absent; a
run whose key is already stored is skipped (a restarted sweep loses only runs in flight).
"""

from __future__ import annotations

import json
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.rl.training import RunResult, TrainConfig
from soaprl.store.sqlite import connect_shared, retry_busy

RESULTS_SCHEMA_VERSION = 1
RESULTS_KIND = "soaprl-results"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS configs (config_hash TEXT PRIMARY KEY, config TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    key TEXT PRIMARY KEY,
    config_hash TEXT NOT NULL REFERENCES configs(config_hash),
    run_index INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    spawn_key TEXT NOT NULL,
    scenario TEXT NOT NULL,
    reward_name TEXT NOT NULL,
    method TEXT NOT NULL,
    reused_policy INTEGER NOT NULL,
    episodes INTEGER NOT NULL,
    restarts INTEGER NOT NULL,
    wall_time REAL NOT NULL,
    final_theta BLOB NOT NULL,
    soaprl_version TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_config ON runs(config_hash, run_index);
CREATE TABLE IF NOT EXISTS episodes (
    run_key TEXT NOT NULL, episode INTEGER NOT NULL, steps INTEGER NOT NULL, ret REAL NOT NULL,
    PRIMARY KEY (run_key, episode)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS evals (
    run_key TEXT NOT NULL, episode INTEGER NOT NULL, steps INTEGER NOT NULL, ret REAL NOT NULL,
    PRIMARY KEY (run_key, episode)
) WITHOUT ROWID;
"""


@dataclass(frozen=True)
class StoredRun:
    """A run as read back: its config and the arrays of :class:`RunResult`."""

    config: TrainConfig
    """The run's configuration."""
    result: RunResult
    """Its curves and final policy."""
    seed: int
    """Root seed (the run's own is SeedSequence(seed, spawn_key=(run_index,)))."""
    soaprl_version: str
    """Package version that wrote it."""


class ResultsStore:
    """Read and write learning curves in an SQLite file (created on first use)."""

    def __init__(self, path: str | Path) -> None:
        from soaprl import __version__

        self.path = Path(path)
        if self.path.is_dir():
            raise SoaprlError(f"{self.path}: is a directory, not a results file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SoaprlError(
                f"cannot write results to {self.path}: cannot create its directory "
                f"({exc.strerror})"
            ) from None
        try:
            self._conn = connect_shared(self.path)
        except (OSError, sqlite3.Error) as exc:
            raise SoaprlError(f"cannot write results to {self.path}: {exc}") from None
        try:
            retry_busy(lambda: self._set_up(__version__))
        except (OSError, sqlite3.Error) as exc:
            self._conn.close()
            raise SoaprlError(f"cannot write results to {self.path}: {exc}") from None
        except BaseException:
            self._conn.close()
            raise
        version = self._meta("schema_version")
        if self._meta("kind") != RESULTS_KIND or version is None:
            self.close()
            raise SoaprlError(f"{self.path} is not a soaprl results file")
        try:
            refuse_newer(self.path, "results schema", version, RESULTS_SCHEMA_VERSION)
        except SoaprlError:
            self.close()
            raise
        self._version = __version__

    def _set_up(self, version: str) -> None:
        """Create the tables and meta rows in one transaction (a no-op on an existing file)."""
        self._conn.execute("BEGIN IMMEDIATE")
        try:
            self._check_foreign()
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    self._conn.execute(statement)
            row = self._conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
            if row is None:
                self._conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [("schema_version", str(RESULTS_SCHEMA_VERSION)),
                     ("kind", RESULTS_KIND), ("created_by", version)],
                )
            self._conn.execute("COMMIT")
        except BaseException:
            self._conn.execute("ROLLBACK")
            raise

    def _check_foreign(self) -> None:
        """Refuse to add tables to an SQLite file that is not a results file (a session...)."""
        tables = {r[0] for r in self._conn.execute(
            "SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            return
        kind = None
        if "meta" in tables:
            try:
                kind = self._meta("kind")
            except sqlite3.Error:
                kind = None
        if kind != RESULTS_KIND:
            raise SoaprlError(f"{self.path} is an SQLite file but not a soaprl results file")

    def _meta(self, key: str) -> str | None:
        row = self._conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def close(self) -> None:
        """Close the connection."""
        self._conn.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def has_run(self, key: str) -> bool:
        """True when the run with this key is stored."""
        return self._conn.execute("SELECT 1 FROM runs WHERE key = ?", (key,)).fetchone() is not None

    def done_keys(self, config: TrainConfig) -> set[str]:
        """Keys of the stored runs of ``config``."""
        rows = self._conn.execute(
            "SELECT key FROM runs WHERE config_hash = ?", (config.config_hash(),)
        ).fetchall()
        return {r[0] for r in rows}

    def write_run(self, config: TrainConfig, result: RunResult) -> bool:
        """Store one run in one transaction; False (and nothing written) if already stored."""
        chash = config.config_hash()
        if result.key != config.run_key(result.run_index):
            raise SoaprlError("run result does not belong to this config (key mismatch)")
        theta = np.ascontiguousarray(result.final_theta, dtype="<f8").tobytes()
        conn = self._conn
        try:
            conn.execute("BEGIN IMMEDIATE")
            try:
                if self.has_run(result.key):
                    conn.execute("ROLLBACK")
                    return False
                conn.execute(
                    "INSERT OR IGNORE INTO configs (config_hash, config) VALUES (?, ?)",
                    (chash, json.dumps(config.to_dict(), sort_keys=True)),
                )
                conn.execute(
                    "INSERT INTO runs VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        result.key, chash, result.run_index, config.seed,
                        json.dumps([result.run_index]), config.scenario, config.reward_name,
                        config.method, int(config.init_theta is not None), config.episodes,
                        result.restarts, result.wall_time, theta, self._version, time.time(),
                    ),
                )
                conn.executemany(
                    "INSERT INTO episodes VALUES (?, ?, ?, ?)",
                    [(result.key, i, int(s), float(r))
                     for i, (s, r) in enumerate(zip(result.steps, result.returns, strict=True))],
                )
                conn.executemany(
                    "INSERT INTO evals VALUES (?, ?, ?, ?)",
                    [(result.key, int(e), int(s), float(r)) for e, s, r in
                     zip(result.eval_episodes, result.eval_steps, result.eval_returns,
                         strict=True)],
                )
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
        except sqlite3.Error as exc:
            raise SoaprlError(f"{self.path}: cannot write a run ({exc})") from None
        return True

    def configs(self) -> list[TrainConfig]:
        """Every config stored, in insertion order."""
        rows = self._conn.execute("SELECT config FROM configs ORDER BY rowid").fetchall()
        return [TrainConfig.from_dict(json.loads(r[0])) for r in rows]

    def read_runs(self, config: TrainConfig | None = None) -> list[StoredRun]:
        """Stored runs (of ``config``, or all), ordered by config and run index."""
        sql = ("SELECT r.key, r.run_index, r.seed, r.restarts, r.wall_time, r.final_theta, "
               "r.soaprl_version, c.config FROM runs r JOIN configs c USING (config_hash)")
        args: tuple[Any, ...] = ()
        if config is not None:
            sql += " WHERE r.config_hash = ?"
            args = (config.config_hash(),)
        sql += " ORDER BY r.config_hash, r.run_index"
        out = []
        for key, idx, seed, restarts, wall, theta, version, cjson in self._conn.execute(sql, args):
            ep = np.array(self._conn.execute(
                "SELECT steps, ret FROM episodes WHERE run_key = ? ORDER BY episode", (key,)
            ).fetchall(), dtype=np.float64).reshape(-1, 2)
            ev = np.array(self._conn.execute(
                "SELECT episode, steps, ret FROM evals WHERE run_key = ? ORDER BY episode", (key,)
            ).fetchall(), dtype=np.float64).reshape(-1, 3)
            result = RunResult(
                run_index=int(idx), key=str(key),
                steps=ep[:, 0].astype(np.int64), returns=ep[:, 1],
                eval_episodes=ev[:, 0].astype(np.int64), eval_steps=ev[:, 1].astype(np.int64),
                eval_returns=ev[:, 2],
                final_theta=np.frombuffer(theta, dtype="<f8").astype(np.float64),
                restarts=int(restarts), wall_time=float(wall),
            )
            out.append(StoredRun(TrainConfig.from_dict(json.loads(cjson)), result, int(seed),
                                 str(version)))
        return out

    def curves(self, config: TrainConfig) -> dict[str, np.ndarray]:
        """Stacked arrays of a config's runs: steps, returns (runs, episodes), evals, indices."""
        runs = self.read_runs(config)
        if not runs:
            return {"run_index": np.zeros(0, dtype=np.int64)}
        return {
            "run_index": np.array([r.result.run_index for r in runs]),
            "steps": np.stack([r.result.steps for r in runs]),
            "returns": np.stack([r.result.returns for r in runs]),
            "eval_episodes": runs[0].result.eval_episodes,
            "eval_steps": np.stack([r.result.eval_steps for r in runs]),
            "eval_returns": np.stack([r.result.eval_returns for r in runs]),
        }
