"""A session or results file is only data: SQL of its own, or a crash's hot journal, is refused.

A trigger, a view, an extra table or index in a file's sqlite_master is "reading runs code" in
SQL form (a trigger added to a session emptied it on ``teach --resume``): every reader and
writer refuses the file with one line naming the object, and leaves it byte-identical. A hot
``-journal`` beside a file (a writer killed mid-write in rollback mode) is refused with one
line saying how to recover it, never read in its half-written state; once recovered, the
file reads at its committed state.
"""

from __future__ import annotations

import contextlib
import hashlib
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from soaprl.cli.main import main
from soaprl.store.sessions import read_session

#: SQL a file must not carry, and the name the refusal must say.
EXTRAS = {
    "trigger": ("CREATE TRIGGER wipe AFTER INSERT ON {table} BEGIN DELETE FROM {table}; END", "wipe"),
    "view": ("CREATE VIEW peek AS SELECT * FROM {table}", "peek"),
    "table": ("CREATE TABLE notes (x)", "notes"),
    "index": ("CREATE INDEX by_kind ON {table} ({column})", "by_kind"),
}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return int(stop.value.code or 0), capsys.readouterr().err


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())
            if p.is_file()}


@pytest.fixture(scope="module")
def made() -> Iterator[Path]:
    """A finished 3-episode session, its reward and a results file, written by soaprl."""
    base = Path(tempfile.mkdtemp(prefix="soaprl-onlydata-"))
    with contextlib.suppress(SystemExit):
        main(["teach", "cartpole", "--max-episodes", "3", "--session", str(base / "s.db")])
    with contextlib.suppress(SystemExit):
        main(["train", "cartpole", "--runs", "1", "--episodes", "2", "--workers", "1",
              "--out", str(base / "results.db")])
    assert len(read_session(base / "s.db").episodes) == 3 and (base / "results.db").is_file()
    yield base
    shutil.rmtree(base, ignore_errors=True)


def _with_extra(src: Path, dst: Path, extra: str, table: str, column: str) -> str:
    shutil.copy(src, dst)
    sql, name = EXTRAS[extra]
    with contextlib.closing(sqlite3.connect(dst)) as conn:
        conn.execute(sql.format(table=table, column=column))
        conn.commit()
    return name


SESSION_COMMANDS = {
    "inspect --verify": lambda s, out: ["inspect", "--verify", s],
    "inspect": lambda s, out: ["inspect", s],
    "learn-reward": lambda s, out: ["learn-reward", s, "--out", str(out / "r.json")],
    "teach --resume": lambda s, out: ["teach", "cartpole", "--resume", s, "--max-episodes", "5"],
    "train --init-policy": lambda s, out: ["train", "cartpole", "--init-policy", s, "--runs", "1",
                                           "--episodes", "2", "--out", str(out / "res.db")],
    "export": lambda s, out: ["export", s, "--dataset-id", "soaprl/x-v0", "--out", str(out / "ds")],
}


@pytest.mark.parametrize("extra", sorted(EXTRAS))
@pytest.mark.parametrize("command", sorted(SESSION_COMMANDS))
def test_a_session_carrying_sql_is_refused_naming_it(made, tmp_path, capsys, extra: str,
                                                      command: str) -> None:
    path = tmp_path / "s.db"
    name = _with_extra(made / "s.db", path, extra, "episodes", "length")
    before = _digest(tmp_path)
    code, err = _run(SESSION_COMMANDS[command](str(path), tmp_path), capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert f"{extra} {name!r}" in lines[0], err
    assert _digest(tmp_path) == before  # nothing written, nothing added


@pytest.mark.parametrize("extra", sorted(EXTRAS))
@pytest.mark.parametrize("command", ["inspect", "train"])
def test_a_results_file_carrying_sql_is_refused_naming_it(made, tmp_path, capsys, extra: str,
                                                           command: str) -> None:
    path = tmp_path / "results.db"
    name = _with_extra(made / "results.db", path, extra, "jobs", "kind")
    before = _digest(tmp_path)
    argv = (["inspect", "--verify", str(path)] if command == "inspect" else
            ["train", "cartpole", "--runs", "2", "--episodes", "2", "--workers", "1", "--out", str(path)])
    code, err = _run(argv, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and f"{extra} {name!r}" in lines[0], err
    assert _digest(tmp_path) == before


def test_the_allowed_objects_come_from_the_schema_ddl() -> None:
    """A table added to the DDL (a new schema version) is allowed with it, by no list of names."""
    from soaprl.store.sqlite import schema_objects

    objects = schema_objects("CREATE TABLE a (k TEXT PRIMARY KEY); CREATE TABLE b (x)")
    assert {(t, n) for t, n, _ in objects} == {("table", "a"), ("table", "b"),
                                                ("index", "sqlite_autoindex_a_1")}


CRASH = '''
import os, sqlite3, sys
conn = sqlite3.connect(sys.argv[1], isolation_level=None)
conn.execute("PRAGMA journal_mode = DELETE")
conn.execute("PRAGMA cache_size = 1")  # spill the uncommitted pages into the file itself
conn.execute("BEGIN")
conn.execute("DELETE FROM episodes WHERE idx = 2")
conn.executemany("INSERT INTO steps VALUES (?, ?, ?, ?, ?)",
                 [(99, t, "[" + "1.0," * 200 + "1.0]", "[0]", "[0]") for t in range(3000)])
os._exit(0)  # killed mid-write: the -journal beside the file is hot
'''


@pytest.fixture
def crashed(made, tmp_path) -> Path:
    path = tmp_path / "s.db"
    shutil.copy(made / "s.db", path)
    subprocess.run([sys.executable, "-c", CRASH, str(path)], check=True, timeout=120)
    assert (tmp_path / "s.db-journal").stat().st_size > 0
    return path


@pytest.mark.parametrize("command", ["inspect --verify", "inspect", "learn-reward", "teach --resume"])
def test_a_hot_journal_is_refused_saying_how_to_recover(crashed, tmp_path, capsys, command: str) -> None:
    before = _digest(tmp_path)
    code, err = _run(SESSION_COMMANDS[command](str(crashed), tmp_path), capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "unfinished" in lines[0] and "recover" in lines[0], err
    assert _digest(tmp_path) == before  # the journal is still there, the file untouched


def test_a_recovered_file_reads_at_its_committed_state(crashed) -> None:
    """The recovery the message gives rolls the crash back: the 3 committed episodes."""
    subprocess.run([sys.executable, "-c", "import sqlite3,sys; sqlite3.connect(sys.argv[1])"
                    ".execute('PRAGMA quick_check')", str(crashed)], check=True, timeout=60)
    assert not crashed.with_name("s.db-journal").exists()
    assert len(read_session(crashed).episodes) == 3



def test_each_schema_version_allows_its_own_ddls_objects() -> None:
    """Derived per version: schema 3's ``answers`` table is allowed in a schema 3 file only."""
    from soaprl.store.sessions import _allowed_objects

    tables = {v: {n for t, n, _ in _allowed_objects(v) if t == "table"} for v in (1, 2, 3)}
    assert tables[1] == tables[2] == {"meta", "episodes", "steps"}
    assert tables[3] == tables[2] | {"answers"}
