"""The study store: participants, their assignment, questionnaire answers, and session copies.

Embedded SQLite by default (``runs/studies/<study>/study.db``); with a ``postgresql://`` URL
(psycopg 3) several server processes or hosts share one store. Each participant-task pair is
an ordinary soaprl session file, taught in the server's working folder; with PostgreSQL
every commit to it (an episode's steps, an answer) also replaces that session's copy in the
``session_files`` table (one transaction), so another process can continue it and ``soaprl
study export`` writes every session out. Those replacements are fenced: each names the
``version`` of the copy it extends (the copy the connection started from, plus one per
commit), and a writer whose copy was extended meanwhile by another process is refused
(`StaleWriter`): no committed episode is ever replaced. Tokens are never stored, only their
SHA-256.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
import secrets
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError


class StaleWriter(SoaprlError):
    """The session's copy in the store was extended by another process since this writer
    started from it: this writer's commit is refused (the participant's page says so)."""

STORE_SCHEMA = 1
STORE_KIND = "soaprl-study"

_TABLES = (
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    """CREATE TABLE IF NOT EXISTS participants (
        token_hash TEXT PRIMARY KEY, position INTEGER NOT NULL UNIQUE, condition TEXT NOT NULL,
        task_order TEXT NOT NULL, created REAL NOT NULL, consented REAL, questionnaire_shown REAL,
        finished REAL)""",
    """CREATE TABLE IF NOT EXISTS answers (
        token_hash TEXT NOT NULL, item TEXT NOT NULL, answer TEXT NOT NULL, shown REAL NOT NULL,
        answered REAL NOT NULL, PRIMARY KEY (token_hash, item))""",
    """CREATE TABLE IF NOT EXISTS progress (
        token_hash TEXT NOT NULL, task TEXT NOT NULL, episodes INTEGER NOT NULL,
        corrections INTEGER NOT NULL, green_light INTEGER NOT NULL, reward REAL,
        updated REAL NOT NULL, below_pace TEXT NOT NULL DEFAULT '[]', PRIMARY KEY (token_hash, task))""",
    """CREATE TABLE IF NOT EXISTS session_files (
        token_hash TEXT NOT NULL, task TEXT NOT NULL, episodes INTEGER NOT NULL, data BLOB NOT NULL,
        version INTEGER NOT NULL DEFAULT 0, PRIMARY KEY (token_hash, task))""",
    # Participants who declined the consent (they never teach).
    "CREATE TABLE IF NOT EXISTS declined (token_hash TEXT PRIMARY KEY, at REAL NOT NULL)",
    # Recruitment: a panel's participant id (Prolific, MTurk, SONA) -> the link slot it got.
    """CREATE TABLE IF NOT EXISTS recruitment (
        panel_id TEXT PRIMARY KEY, position INTEGER NOT NULL UNIQUE, token TEXT NOT NULL,
        claimed REAL NOT NULL)""",
)
#: Columns added since a store's first release: (table, column, definition), added where missing.
_ADDED_COLUMNS = (
    ("progress", "below_pace", "TEXT NOT NULL DEFAULT '[]'"),
    ("session_files", "version", "INTEGER NOT NULL DEFAULT 0"),
)

#: Characters a CSV cell may not start with: a spreadsheet would read the cell as a formula.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def below_pace(episode_extra: dict[str, Any]) -> bool:
    """Whether an episode's recorded pace (``extra["pace"]``, see `soaprl.server.live.PaceMeter`)
    fell below 90% of the intended frame rate."""
    pace = episode_extra.get("pace")
    return bool(isinstance(pace, dict) and pace.get("below_pace"))


def snapshot(path: Path) -> bytes:
    """A consistent copy of a SQLite session file being written (its WAL included)."""
    conn = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        data = conn.serialize()
    finally:
        conn.close()
    # Header bytes 18-19 say WAL (2); a copy has no -wal file beside it: mark it rollback (1).
    return data[:18] + b"\x01\x01" + data[20:]


class _Rows:
    """Rows fetched while the lock was held (so no other thread's statement interleaves)."""

    def __init__(self, rows: list) -> None:
        self.rows = rows

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None

    def fetchall(self) -> list:
        return self.rows


_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]+)://")


def check_store_file(url: str, *, create: bool = True) -> None:
    """Refuse, before anything is made, a ``--db`` that is not a study store: a URL of another
    scheme than postgresql://, and (through `soaprl.paths.check_output`) a link, a device, a
    directory, a session, a results file or another program's SQLite; ``create`` False: a
    missing file too."""
    from soaprl.paths import check_output

    scheme = _SCHEME.match(url)
    if scheme:
        raise SoaprlError(f"--db {mask_url(url)}: unknown URL scheme {scheme.group(1)!r}; give a "
                          "postgresql:// URL or a file name")
    from soaprl.store.sqlite import refuse_other_kind

    path = Path(url)
    check_output(path, "study store", exist_ok=True)
    refuse_other_kind(path, STORE_KIND, "study store")
    if not create and not path.exists():
        raise SoaprlError(f"{path}: no such study store")


def mask_url(url: str) -> str:
    """``url`` with its password (if any) replaced by ``***``: what a console line may show."""
    from urllib.parse import urlsplit, urlunsplit

    try:
        parts = urlsplit(url)
    except ValueError:
        return "<the --db URL>"
    if parts.password is None:
        return url
    host = parts.hostname or ""
    if parts.port is not None:
        host = f"{host}:{parts.port}"
    user = parts.username or ""
    return urlunsplit(parts._replace(netloc=f"{user}:***@{host}"))


def _without_secret(text: str, url: str) -> str:
    from urllib.parse import unquote, urlsplit

    try:
        password = urlsplit(url).password
    except ValueError:
        password = None
    for secret in {password, unquote(password or "")} - {None, ""}:
        text = text.replace(secret, "***")
    return text


def token_hash(token: str) -> str:
    """SHA-256 of a token (what the store keeps)."""
    return hashlib.sha256(token.encode()).hexdigest()


def participant_id(hashed: str) -> str:
    """The participant id shown and exported everywhere: the token hash's first 16 hex digits.

    64 bits: the session file names, the dashboard, answers.csv and the sessions' metadata
    use this one form (the full hash stays inside the store).
    """
    return hashed[:16]


def csv_cell(value: Any) -> Any:
    """A CSV cell a spreadsheet shows as text: a leading quote before ``= + - @``, tab or CR."""
    if isinstance(value, str) and value.startswith(FORMULA_START):
        return "'" + value
    return value


class StudyStore:
    """One study's store (SQLite file or PostgreSQL database)."""

    def __init__(self, url: str, study_name: str, *, create: bool = True) -> None:
        self.url = url
        # Live connections commit from their own threads: one statement or transaction at a time.
        self._lock = threading.RLock()
        self.postgres = url.startswith(("postgresql://", "postgres://"))
        if self.postgres:
            try:
                import psycopg
            except ImportError:
                raise SoaprlError("--db postgresql://... needs psycopg: pip install 'soaprl[server]'"
                                  ) from None
            try:
                self._conn: Any = psycopg.connect(url, autocommit=True)
            except psycopg.Error as exc:
                why = _without_secret(str(exc).strip().splitlines()[0], url)
                raise SoaprlError(f"cannot connect to {mask_url(url)}: {why}") from None
        else:
            check_store_file(url, create=create)
            try:
                Path(url).parent.mkdir(parents=True, exist_ok=True)
                self._conn = sqlite3.connect(url, isolation_level=None, check_same_thread=False,
                                             timeout=30)
                self._conn.execute("PRAGMA journal_mode=WAL")
            except (OSError, sqlite3.Error) as exc:
                raise SoaprlError(f"cannot use study store {url}: {exc}") from None
        with self.transaction():
            for sql in _TABLES:
                self._exec(sql.replace("BLOB", "BYTEA") if self.postgres else sql)
            for table, column, definition in _ADDED_COLUMNS:
                if column not in self._columns(table):
                    self._exec(f"ALTER TABLE {table} ADD COLUMN {column} {definition}")
        recorded = self.meta("study")
        if recorded is None:
            self.set_meta("kind", STORE_KIND)
            self.set_meta("schema", STORE_SCHEMA)
            self.set_meta("study", study_name)
        elif recorded != study_name:
            raise SoaprlError(f"{mask_url(url)}: the store belongs to study {recorded!r}, not "
                              f"{study_name!r}")

    # --- plumbing -------------------------------------------------------------------------

    def _exec(self, sql: str, args: Sequence[Any] = ()) -> Any:
        if self.postgres:
            sql = sql.replace("?", "%s")
        with self._lock:
            cursor = self._conn.execute(sql, tuple(args))
            if cursor.description is not None:
                return _Rows(cursor.fetchall())
            return cursor

    def _columns(self, table: str) -> set[str]:
        if self.postgres:
            rows = self._exec("SELECT column_name FROM information_schema.columns WHERE table_name = ?",
                              (table,)).fetchall()
            return {r[0] for r in rows}
        return {r[1] for r in self._exec(f"PRAGMA table_info({table})").fetchall()}

    @contextmanager
    def transaction(self) -> Iterator[None]:
        """One transaction (all or nothing)."""
        with self._lock:
            if self.postgres:
                with self._conn.transaction():
                    yield
            else:
                self._conn.execute("BEGIN IMMEDIATE")
                try:
                    yield
                except BaseException:
                    self._conn.execute("ROLLBACK")
                    raise
                self._conn.execute("COMMIT")

    def close(self) -> None:
        """Close the connection."""
        self._conn.close()

    def meta(self, key: str) -> Any:
        """A meta value (JSON), or None."""
        row = self._exec("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def set_meta(self, key: str, value: Any) -> None:
        """Set a meta value (JSON)."""
        self._exec("INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT (key) DO UPDATE "
                   "SET value = excluded.value", (key, json.dumps(value)))

    # --- participants ---------------------------------------------------------------------

    def add_participant(self, token: str, condition: str, task_order: Sequence[str]) -> int:
        """Record a new participant at the next position; their position."""
        with self.transaction():
            row = self._exec("SELECT COALESCE(MAX(position), -1) FROM participants").fetchone()
            position = int(row[0]) + 1
            self._exec("INSERT INTO participants (token_hash, position, condition, task_order, "
                       "created) VALUES (?, ?, ?, ?, ?)",
                       (token_hash(token), position, condition, json.dumps(list(task_order)),
                        time.time()))
        return position

    def count(self) -> int:
        """Participants recorded so far."""
        return int(self._exec("SELECT COUNT(*) FROM participants").fetchone()[0])

    def participant(self, token: str) -> dict[str, Any] | None:
        """The participant whose token this is, or None."""
        row = self._exec("SELECT token_hash, position, condition, task_order, consented, "
                         "questionnaire_shown, finished FROM participants WHERE token_hash = ?",
                         (token_hash(token),)).fetchone()
        if row is None:
            return None
        return {"token_hash": row[0], "position": int(row[1]), "condition": row[2],
                "task_order": json.loads(row[3]), "consented": row[4],
                "questionnaire_shown": row[5], "finished": row[6]}

    def mark(self, hashed: str, column: str) -> None:
        """Set a participant's time stamp (consented, questionnaire_shown, finished) once."""
        if column not in ("consented", "questionnaire_shown", "finished"):
            raise SoaprlError(f"unknown participant time stamp {column!r}")
        self._exec(f"UPDATE participants SET {column} = ? WHERE token_hash = ? AND {column} IS NULL",
                   (time.time(), hashed))

    def participants(self) -> list[dict[str, Any]]:
        """Every participant in order, with progress per task."""
        rows = self._exec("SELECT token_hash, position, condition, task_order, consented, finished "
                          "FROM participants ORDER BY position").fetchall()
        prog: dict[str, dict[str, dict]] = {}
        for h, task, eps, corr, green, reward, updated, slow in self._exec(
                "SELECT token_hash, task, episodes, corrections, green_light, reward, updated, "
                "below_pace FROM progress").fetchall():
            prog.setdefault(h, {})[task] = {"episodes": int(eps), "corrections": int(corr),
                                            "green_light": bool(green), "reward": reward,
                                            "updated": updated, "below_pace": json.loads(slow)}
        return [{"token_hash": h, "position": int(p), "condition": c, "task_order": json.loads(o),
                 "consented": cons, "finished": fin, "progress": prog.get(h, {})}
                for h, p, c, o, cons, fin in rows]

    # --- teaching -------------------------------------------------------------------------

    def record_progress(self, hashed: str, task: str, episodes: int, corrections: int,
                        green: bool, reward: float | None, session_file: Path | None, *,
                        fence: int | None = None, below_pace: Sequence[int] = ()) -> int | None:
        """After a commit to a session: the dashboard's numbers (``below_pace``: the episodes
        that fell below pace) and, with PostgreSQL, the session's copy.

        The copy replaces the one of version ``fence`` (None: there was none) and becomes
        version ``fence + 1``, returned (the next commit's fence); a copy of another version
        means another process extended the session meanwhile: `StaleWriter`, and nothing is
        changed. Without PostgreSQL: None.
        """
        with self.transaction():
            self._exec("INSERT INTO progress (token_hash, task, episodes, corrections, green_light, "
                       "reward, updated, below_pace) VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT "
                       "(token_hash, task) DO UPDATE SET episodes = excluded.episodes, corrections = "
                       "excluded.corrections, green_light = excluded.green_light, reward = "
                       "excluded.reward, updated = excluded.updated, below_pace = excluded.below_pace",
                       (hashed, task, episodes, corrections, int(green), reward, time.time(),
                        json.dumps(list(below_pace))))
            if not (self.postgres and session_file is not None):
                return None
            data = snapshot(session_file)
            version = 1 if fence is None else fence + 1
            if fence is None:
                cursor = self._exec("INSERT INTO session_files (token_hash, task, episodes, data, "
                                    "version) VALUES (?, ?, ?, ?, ?) ON CONFLICT (token_hash, task) "
                                    "DO NOTHING", (hashed, task, episodes, data, version))
            else:
                cursor = self._exec("UPDATE session_files SET episodes = ?, data = ?, version = ? "
                                    "WHERE token_hash = ? AND task = ? AND version = ?",
                                    (episodes, data, version, hashed, task, fence))
            if cursor.rowcount != 1:
                raise StaleWriter("this session was continued in another window or on another "
                                  "server since this page started; reload the page to go on from "
                                  "there (nothing you taught there is lost)")
            return version

    def session_copy(self, hashed: str, task: str) -> tuple[int, bytes, int] | None:
        """(episodes, file bytes, version) of a session kept in PostgreSQL, or None."""
        row = self._exec("SELECT episodes, data, version FROM session_files WHERE token_hash = ? "
                         "AND task = ?", (hashed, task)).fetchone()
        return None if row is None else (int(row[0]), bytes(row[1]), int(row[2]))

    def session_copies(self) -> list[tuple[str, str, bytes]]:
        """(token hash, task, file bytes) of every session kept in the store."""
        return [(h, t, bytes(d)) for h, t, d in
                self._exec("SELECT token_hash, task, data FROM session_files").fetchall()]

    # --- questionnaire --------------------------------------------------------------------

    def save_answers(self, hashed: str, answers: dict[str, str], shown: float) -> None:
        """Record the questionnaire's answers (once: a second submission is refused)."""
        with self.transaction():
            row = self._exec("SELECT COUNT(*) FROM answers WHERE token_hash = ?", (hashed,)).fetchone()
            if int(row[0]):
                raise SoaprlError("the questionnaire was already submitted")
            now = time.time()
            for item, answer in answers.items():
                self._exec("INSERT INTO answers (token_hash, item, answer, shown, answered) "
                           "VALUES (?, ?, ?, ?, ?)", (hashed, item, answer, shown, now))
            self._exec("UPDATE participants SET finished = ? WHERE token_hash = ?", (now, hashed))

    def answers_csv(self) -> str:
        """Every answer as CSV: participant (`participant_id`), condition, item, answer, times,
        and the panel id of a recruited participant.

        A cell that a spreadsheet would read as a formula (``= + - @``, tab, CR first) gets a
        leading quote (`csv_cell`): answers and study-file texts are data, never formulas.
        """
        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(["participant", "condition", "item", "answer", "shown", "answered",
                         "panel_id"])
        for hashed, *rest, panel in self._exec(
                "SELECT a.token_hash, p.condition, a.item, a.answer, a.shown, a.answered, r.panel_id"
                " FROM answers a JOIN participants p ON p.token_hash = a.token_hash "
                "LEFT JOIN recruitment r ON r.position = p.position "
                "ORDER BY p.position, a.item").fetchall():
            writer.writerow([csv_cell(v) for v in (participant_id(hashed), *rest, panel or "")])
        return out.getvalue()

    def episodes_csv(self, sessions: Sequence[Path]) -> str:
        """One row per episode of the given session files: participant, condition, task,
        episode, whether it is answered, steps, corrections, preference, green light and its
        pace (intended and achieved Hz, late frames, ``below_pace``: under 90% of intended)."""
        from soaprl.store.sessions import read_session

        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(["participant", "condition", "task", "episode", "answered", "steps",
                         "corrections", "preference", "green_light", "intended_hz", "achieved_hz",
                         "late_frames", "below_pace"])
        for path in sessions:
            session = read_session(path)
            study = session.config.get("study", {})
            episodes = [(e, True) for e in session.episodes]
            if session.pending is not None:
                episodes.append((session.pending, False))
            for ep, answered in episodes:
                pace = ep.extra["pace"] if isinstance(ep.extra.get("pace"), dict) else {}
                row = [study.get("participant", ""), study.get("condition", ""), session.task,
                       ep.index, answered, ep.length, ep.n_corrections,
                       ep.preference if answered else "", ep.green_light if answered else "",
                       pace.get("intended_hz", ""), pace.get("achieved_hz", ""),
                       pace.get("late_frames", ""), below_pace(ep.extra)]
                writer.writerow([csv_cell(v) for v in row])
        return out.getvalue()

    # --- consent declined, recruitment ------------------------------------------------------

    def decline(self, hashed: str) -> None:
        """Record that a participant declined the consent (once; they cannot teach)."""
        self._exec("INSERT INTO declined (token_hash, at) VALUES (?, ?) ON CONFLICT (token_hash) "
                   "DO NOTHING", (hashed, time.time()))

    def declined(self, hashed: str) -> bool:
        """Whether the participant declined the consent."""
        return self._exec("SELECT 1 FROM declined WHERE token_hash = ?", (hashed,)).fetchone() is not None

    def claim_slot(self, panel_id: str) -> str | None:
        """The participant token of the link slot of a panel's participant id, or None (full).

        The first time an id comes, it gets the first free slot (a participant who has not
        consented, declined or been claimed): the slot gets a new token (its old link in
        links.txt stops working) and the mapping is recorded; the same id gets the same slot
        (token) again. With two servers racing for one slot, the loser takes the next one.
        """
        for _attempt in range(5):
            try:
                with self.transaction():
                    row = self._exec("SELECT token FROM recruitment WHERE panel_id = ?",
                                     (panel_id,)).fetchone()
                    if row is not None:
                        return str(row[0])
                    free = self._exec(
                        "SELECT p.position FROM participants p WHERE p.consented IS NULL AND "
                        "NOT EXISTS (SELECT 1 FROM recruitment r WHERE r.position = p.position) AND "
                        "NOT EXISTS (SELECT 1 FROM declined d WHERE d.token_hash = p.token_hash) AND "
                        "NOT EXISTS (SELECT 1 FROM progress g WHERE g.token_hash = p.token_hash) "
                        "ORDER BY p.position LIMIT 1").fetchone()
                    if free is None:
                        return None
                    token = secrets.token_urlsafe(18)
                    self._exec("UPDATE participants SET token_hash = ? WHERE position = ? AND "
                               "consented IS NULL", (token_hash(token), int(free[0])))
                    self._exec("INSERT INTO recruitment (panel_id, position, token, claimed) "
                               "VALUES (?, ?, ?, ?)", (panel_id, int(free[0]), token, time.time()))
                    return token
            except Exception as exc:  # a concurrent claim of the same slot or id: try again
                if "unique" not in str(exc).lower() and "duplicate" not in str(exc).lower():
                    raise
        raise SoaprlError("could not claim a link slot (too many concurrent claims); try again")

    def participant_extras(self) -> dict[str, dict[str, Any]]:
        """Per token hash: declined, questionnaire shown (time) and panel id (the dashboard's)."""
        out: dict[str, dict[str, Any]] = {}
        for hashed, shown, declined, panel in self._exec(
                "SELECT p.token_hash, p.questionnaire_shown, d.at, r.panel_id FROM participants p "
                "LEFT JOIN declined d ON d.token_hash = p.token_hash "
                "LEFT JOIN recruitment r ON r.position = p.position").fetchall():
            out[hashed] = {"questionnaire_shown": shown, "declined": declined is not None,
                           "panel_id": panel}
        return out
