"""Every command against every class of bad input, in one table.

Each cell runs the command in-process and asserts: exit code 2, exactly one line on stderr
starting ``error:``, every file in the scratch folder byte-identical and no file added (no
temporary file left). A cell is ``None`` where the class does not apply to that argument
(the reason is in :data:`NOT_APPLICABLE`).

The read-only class needs permissions that bind: as root (CI) the command runs with the
effective uid of ``nobody`` for that call; otherwise a folder of mode 0555 suffices.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sqlite3
import stat
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from soaprl.cli.main import main

CLASSES = ("missing", "directory", "empty", "wrong-kind", "foreign-sqlite", "newer-version",
           "read-only", "long-name")
LONG = "n" * 300
NOBODY = 65534

#: Why a cell of the table has no bad input to try.
NOT_APPLICABLE = {
    "missing": "an output that does not exist yet is the normal case",
    "directory": "reproduce and demo write into a folder",
    "empty": "an empty results file is a new one (nothing in it to lose)",
    "newer-version": "TOML experiment configs carry no version",
    "read-only": "reading from a read-only folder works (test_inputs_in_a_read_only_folder_are_read)",
    "foreign-sqlite": "not an SQLite argument",
}


class Files:
    """The scratch folder: valid inputs written by soaprl, and one bad file of each class."""

    def __init__(self, base: Path) -> None:
        self.base = base
        self.ro = base / "ro"

    def __getattr__(self, name: str) -> str:
        """``f.newer_results_db`` is the path of ``newer-results.db`` in the folder."""
        stem, sep, suffix = name.rpartition("_")
        return str(self.base / (f"{stem.replace('_', '-')}.{suffix}" if sep else name))


def _newer_session(src: Path, dst: Path) -> None:
    from soaprl.store.sessions import META_CHECKSUM, _dumps, _meta_checksum

    shutil.copy(src, dst)
    with sqlite3.connect(dst) as conn:
        conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
        rows = dict(conn.execute("SELECT key, value FROM meta").fetchall())
        conn.execute("UPDATE meta SET value = ? WHERE key = ?", (_dumps(_meta_checksum(rows)), META_CHECKSUM))
    conn.close()


@pytest.fixture(scope="module")
def files() -> Iterator[Files]:
    base = Path(tempfile.mkdtemp(prefix="soaprl-badinput-"))
    base.chmod(0o755)  # nobody (the read-only cells under root) must reach the inputs
    f = Files(base)
    with contextlib.suppress(SystemExit):
        main(["teach", "cartpole", "--max-episodes", "2", "--session", str(base / "s.db")])
    with contextlib.suppress(SystemExit):
        main(["train", "cartpole", "--runs", "1", "--episodes", "2", "--out", str(base / "results.db")])
    assert (base / "s.reward.json").is_file() and (base / "results.db").is_file()
    shutil.copy(base / "s.reward.json", base / "r.json")
    from soaprl.experiments.config import builtin_config_names
    from soaprl.task import get_task

    name = next(n for n in builtin_config_names("cartpole") if n.endswith("-quick"))
    shutil.copy(get_task("cartpole").configs / f"{name}.toml", base / "c.toml")
    for d in ("dir.db", "dir.json", "dir.toml", "dir.png", "full"):
        (base / d).mkdir()
    (base / "full" / "notes.txt").write_text("mine\n")
    for e in ("empty.db", "empty.json", "empty.toml"):
        (base / e).write_bytes(b"")
    (base / "text.txt").write_text("hello\n")
    conn = sqlite3.connect(base / "foreign.db")
    conn.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    conn.execute("INSERT INTO meta VALUES ('kind', 'another-app')")
    conn.commit()
    conn.close()
    (base / "foreign.json").write_text(json.dumps({"name": "another app's settings"}))
    (base / "foreign.toml").write_text("[tool.other]\nsetting = 1\n")
    _newer_session(base / "s.db", base / "newer.db")
    doc = json.loads((base / "r.json").read_text())
    (base / "newer.json").write_text(json.dumps({**doc, "format_version": 99}))
    shutil.copy(base / "results.db", base / "newer-results.db")
    with sqlite3.connect(base / "newer-results.db") as conn:
        conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    conn.close()
    f.ro.mkdir()
    shutil.copy(base / "s.db", f.ro / "s.db")
    f.ro.chmod(0o555)
    yield f
    f.ro.chmod(0o755)
    shutil.rmtree(base, ignore_errors=True)


Argv = Callable[[Files], list[str]]

# Inputs of each kind, by class.
SESSION_IN = {
    "missing": lambda f: f.missing_db, "directory": lambda f: f.dir_db, "empty": lambda f: f.empty_db,
    "wrong-kind": lambda f: f.r_json, "foreign-sqlite": lambda f: f.foreign_db,
    "newer-version": lambda f: f.newer_db, "long-name": lambda f: str(f.base / f"{LONG}.db"),
}
REWARD_IN = {
    "missing": lambda f: f.missing_json, "directory": lambda f: f.dir_json,
    "empty": lambda f: f.empty_json, "wrong-kind": lambda f: f.foreign_json,
    "foreign-sqlite": lambda f: f.foreign_db, "newer-version": lambda f: f.newer_json,
    "long-name": lambda f: str(f.base / f"{LONG}.json"),
}
CONFIG_IN = {
    "missing": lambda f: f.missing_toml, "directory": lambda f: f.dir_toml,
    "empty": lambda f: f.empty_toml, "wrong-kind": lambda f: f.r_json,
    "foreign-sqlite": lambda f: f.foreign_db, "long-name": lambda f: str(f.base / f"{LONG}.toml"),
}

TEACH = ["teach", "cartpole", "--max-episodes", "2"]
TRAIN = ["train", "cartpole", "--runs", "1", "--episodes", "2"]
REPRODUCE = ["reproduce", "cartpole", "--quick"]


def _inputs(prefix: Callable[[Files], list[str]], table: dict, suffix: Callable[[Files], list[str]]
            ) -> dict[str, Argv | None]:
    return {c: (None if c not in table else
                (lambda f, get=table[c]: [*prefix(f), get(f), *suffix(f)])) for c in CLASSES}


def _outputs(cells: dict[str, Argv]) -> dict[str, Argv | None]:
    return {c: cells.get(c) for c in CLASSES}


def _no(_: Files) -> list[str]:
    return []


TABLE: dict[str, dict[str, Argv | None]] = {
    "teach --resume": _inputs(lambda f: [*TEACH, "--resume"], SESSION_IN, _no),
    "teach --init-reward": _inputs(lambda f: [*TEACH, "--init-reward"], REWARD_IN,
                                   lambda f: ["--session", f.new_db]),
    "teach --init-policy": _inputs(lambda f: [*TEACH, "--init-policy"], SESSION_IN,
                                   lambda f: ["--session", f.new_db]),
    "teach --session": _outputs({
        "directory": lambda f: [*TEACH, "--session", f.dir_db],
        "empty": lambda f: [*TEACH, "--session", f.empty_db],
        "wrong-kind": lambda f: [*TEACH, "--session", f.r_json],
        "foreign-sqlite": lambda f: [*TEACH, "--session", f.foreign_db],
        "read-only": lambda f: [*TEACH, "--session", str(f.ro / "new.db")],
        "long-name": lambda f: [*TEACH, "--session", str(f.base / f"{'n' * 240}.db")],
    }),
    "inspect": {**_inputs(lambda f: ["inspect"], SESSION_IN, _no), "wrong-kind":
                lambda f: ["inspect", f.text_txt]},
    "inspect --verify": {**_inputs(lambda f: ["inspect", "--verify"], SESSION_IN, _no),
                         "wrong-kind": lambda f: ["inspect", "--verify", f.text_txt]},
    "learn-reward": _inputs(lambda f: ["learn-reward"], SESSION_IN, lambda f: ["--out", f.new_json]),
    "learn-reward --out": _outputs({
        "directory": lambda f: ["learn-reward", f.s_db, "--out", f.dir_json],
        "empty": lambda f: ["learn-reward", f.s_db, "--out", f.empty_json],
        "wrong-kind": lambda f: ["learn-reward", f.s_db, "--out", f.foreign_json],
        "read-only": lambda f: ["learn-reward", f.s_db, "--out", str(f.ro / "r.json")],
        "long-name": lambda f: ["learn-reward", f.s_db, "--out", str(f.base / f"{'n' * 240}.json")],
    }),
    "plot-reward": _inputs(lambda f: ["plot-reward"], REWARD_IN, lambda f: ["--out", f.new_png]),
    "plot-reward --out": _outputs({
        "directory": lambda f: ["plot-reward", f.r_json, "--out", f.dir_png],
        "wrong-kind": lambda f: ["plot-reward", f.r_json, "--out", f.text_txt],
        "read-only": lambda f: ["plot-reward", f.r_json, "--out", str(f.ro / "p.png")],
        "long-name": lambda f: ["plot-reward", f.r_json, "--out", str(f.base / f"{LONG}.png")],
    }),
    "train --reward": _inputs(lambda f: [*TRAIN, "--reward"], REWARD_IN, lambda f: ["--out", f.new_db]),
    "train --init-policy": _inputs(lambda f: [*TRAIN, "--init-policy"], SESSION_IN,
                                   lambda f: ["--out", f.new_db]),
    "train --out": _outputs({
        "directory": lambda f: [*TRAIN, "--out", f.dir_db],
        "wrong-kind": lambda f: [*TRAIN, "--out", f.s_db],
        "foreign-sqlite": lambda f: [*TRAIN, "--out", f.foreign_db],
        "newer-version": lambda f: [*TRAIN, "--out", f.newer_results_db],
        "read-only": lambda f: [*TRAIN, "--out", str(f.ro / "results.db")],
        "long-name": lambda f: [*TRAIN, "--out", str(f.base / f"{LONG}.db")],
    }),
    "reproduce --config": _inputs(lambda f: [*REPRODUCE, "--config"], CONFIG_IN,
                                  lambda f: ["--out", f.new_out]),
    "reproduce --out": _outputs({
        "wrong-kind": lambda f: [*REPRODUCE, "--out", f.text_txt],
        "read-only": lambda f: [*REPRODUCE, "--out", str(f.ro / "out")],
        "long-name": lambda f: [*REPRODUCE, "--out", str(f.base / LONG)],
    }),
    "demo --out": _outputs({
        "wrong-kind": lambda f: ["demo", "--out", f.text_txt],
        "foreign-sqlite": lambda f: ["demo", "--out", f.foreign_db],
        "directory": lambda f: ["demo", "--out", f.full],
        "read-only": lambda f: ["demo", "--out", str(f.ro / "demo")],
        "long-name": lambda f: ["demo", "--out", str(f.base / LONG)],
    }),
}
CELLS = [(subject, c) for subject, row in TABLE.items() for c in CLASSES if row[c] is not None]


def _snapshot(base: Path) -> dict[str, bytes | None]:
    out: dict[str, bytes | None] = {}
    for p in sorted(base.rglob("*")):
        out[str(p.relative_to(base))] = None if p.is_dir() else p.read_bytes()
    return out


@contextlib.contextmanager
def _read_only_user() -> Iterator[None]:
    """Make write permissions bind: as root, run as ``nobody`` for the duration."""
    if os.geteuid() != 0:
        yield
        return
    os.setegid(NOBODY)
    os.seteuid(NOBODY)
    try:
        yield
    finally:
        os.seteuid(0)
        os.setegid(0)


def run(argv: list[str], capsys: pytest.CaptureFixture[str], as_nobody: bool = False) -> tuple[int, str]:
    """Run the CLI in this process; (exit code, stderr)."""
    capsys.readouterr()
    guard = _read_only_user() if as_nobody else contextlib.nullcontext()
    with guard, pytest.raises(SystemExit) as stop:
        main(argv)
    return int(stop.value.code or 0), capsys.readouterr().err


@pytest.mark.parametrize(("subject", "bad"), CELLS, ids=[f"{s}|{c}" for s, c in CELLS])
def test_bad_input(files: Files, capsys, monkeypatch, subject: str, bad: str) -> None:
    monkeypatch.chdir(files.base)  # a default path written by mistake would show as a new file
    argv = TABLE[subject][bad](files)
    before = _snapshot(files.base)
    code, err = run(argv, capsys, as_nobody=bad == "read-only")
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    after = _snapshot(files.base)
    assert sorted(after) == sorted(before), f"files added or removed: {set(after) ^ set(before)}"
    changed = [k for k in before if before[k] != after[k]]
    assert not changed, f"changed: {changed}"


def test_inputs_in_a_read_only_folder_are_read(files: Files, capsys) -> None:
    # The read-only class for inputs: reading needs no write access and writes nothing there.
    before = _snapshot(files.ro)
    code, err = run(["inspect", "--verify", str(files.ro / "s.db")], capsys, as_nobody=True)
    assert code == 0, err
    assert _snapshot(files.ro) == before


def test_help_shows_plain_types(capsys) -> None:
    for command in ("teach", "inspect", "learn-reward", "plot-reward", "train", "reproduce", "demo"):
        capsys.readouterr()
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = capsys.readouterr().out
        for leak in ("<str>", "<int>", "<path>", "<float>", "list[", "{"):
            assert leak not in text, (command, leak, text)


def test_no_arguments_lists_the_commands_and_version(capsys) -> None:
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main([])
    out = capsys.readouterr().out
    assert stop.value.code in (0, None)
    for command in ("teach", "inspect", "learn-reward", "plot-reward", "train", "reproduce", "demo"):
        assert command in out
    with pytest.raises(SystemExit):
        main(["--version"])
    from soaprl._version import __version__

    assert capsys.readouterr().out.splitlines()[0] == f"soaprl {__version__}"  # then the SIMD target line


def test_file_modes_follow_the_umask(files: Files, capsys, tmp_path) -> None:
    # Rewards are written like sessions: 0666 less the umask (0644 under the usual 022).
    mask = os.umask(0o027)
    try:
        code, err = run(["learn-reward", files.s_db, "--out", str(tmp_path / "r.json")], capsys)
    finally:
        os.umask(mask)
    assert code == 0, err
    assert stat.S_IMODE(os.stat(tmp_path / "r.json").st_mode) == 0o640
    assert stat.S_IMODE(os.stat(files.s_db).st_mode) == stat.S_IMODE(os.stat(files.r_json).st_mode)
