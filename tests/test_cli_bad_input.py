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
        if p.is_symlink():  # a link is compared as a link (a dangling one has no bytes)
            out[str(p.relative_to(base))] = b"-> " + os.fsencode(os.readlink(p))
        elif stat.S_ISFIFO(p.lstat().st_mode):  # reading a FIFO would wait for a writer
            out[str(p.relative_to(base))] = b"fifo %d" % p.lstat().st_ino
        else:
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


# --- every output option x every class of unsafe output ----------------------------------------

OUTPUT_CLASSES = ("existing", "own-input", "symlink", "dangling-symlink", "device")
#: What each class's one line must say.
OUTPUT_SAYS = {"existing": "already exists", "own-input": "input of this command",
               "symlink": "symbolic link", "dangling-symlink": "symbolic link",
               "device": "device or special file"}
DEVICE = "/dev/null"


@pytest.fixture(scope="module")
def out_files(files: Files) -> Files:
    """Beside the inputs: links to a file of the folder, dangling links, a user's own folder."""
    b = files.base
    (b / "fig.png").write_bytes(b"\x89PNG user's own figure")
    shutil.copy(b / "s.db", b / "sess.json")  # a session whose name says .json (learn-reward's --out)
    (b / "victim.txt").write_text("the file a link points to\n")
    for name in ("link.db", "link.json", "link.png"):
        (b / name).symlink_to(b / "victim.txt")
    for name in ("dangling.db", "dangling.json", "dangling.png"):
        (b / name).symlink_to(b / "nowhere")
    os.mkfifo(b / "fifo.json")  # a special file with the name an option insists on
    (b / "linkdir").symlink_to(b / "full")
    (b / "danglingdir").symlink_to(b / "nowhere-dir")
    (b / "theirs").mkdir()
    (b / "theirs" / "report.md").write_text("# my own report\n")
    own = b / "own"  # reproduce's own folder (marked) holding its config input, and a link
    own.mkdir()
    (own / ".soaprl-reproduce").write_text("made by soaprl reproduce\n")
    shutil.copy(b / "c.toml", own / "c.toml")
    linked = b / "linked"
    linked.mkdir()
    (linked / ".soaprl-reproduce").write_text("made by soaprl reproduce\n")
    (linked / "report.md").symlink_to(b / "victim.txt")
    return files


#: Why a cell of the output table has nothing to refuse.
OUTPUT_NOT_APPLICABLE = {
    ("train --out", "existing"): "a results store is continued (stored runs are skipped)",
    ("demo --out", "own-input"): "the demo reads no file",
    ("export --out", "own-input"): "the session may lie anywhere; the dataset goes into a new folder",
}

OUT_TABLE: dict[str, dict[str, Argv]] = {
    "teach --session": {
        "existing": lambda f: [*TEACH, "--session", f.results_db],
        "own-input": lambda f: [*TEACH, "--init-policy", f.s_db, "--session", f.s_db],
        "symlink": lambda f: [*TEACH, "--session", f.link_db],
        "dangling-symlink": lambda f: [*TEACH, "--session", f.dangling_db],
        "device": lambda f: [*TEACH, "--session", DEVICE],
    },
    "teach --reward-out": {
        "existing": lambda f: [*TEACH, "--session", f.new_db, "--reward-out", f.r_json],
        "own-input": lambda f: [*TEACH, "--init-reward", f.r_json, "--session", f.new_db,
                                "--reward-out", f.r_json],
        "symlink": lambda f: [*TEACH, "--session", f.new_db, "--reward-out", f.link_json],
        "dangling-symlink": lambda f: [*TEACH, "--session", f.new_db, "--reward-out", f.dangling_json],
        "device": lambda f: [*TEACH, "--session", f.new_db, "--reward-out", DEVICE],
    },
    "teach --resume --reward-out": {
        "existing": lambda f: ["teach", "cartpole", "--resume", f.s_db, "--reward-out", f.r_json],
        "own-input": lambda f: ["teach", "cartpole", "--resume", f.s_db, "--reward-out", f.s_db],
        "symlink": lambda f: ["teach", "cartpole", "--resume", f.s_db, "--reward-out", f.link_json],
        "dangling-symlink": lambda f: ["teach", "cartpole", "--resume", f.s_db, "--reward-out",
                                       f.dangling_json],
        "device": lambda f: ["teach", "cartpole", "--resume", f.s_db, "--reward-out", DEVICE],
    },
    "learn-reward --out": {
        "existing": lambda f: ["learn-reward", f.s_db, "--out", f.r_json],
        "own-input": lambda f: ["learn-reward", f.sess_json, "--out", f.sess_json, "--force"],
        "symlink": lambda f: ["learn-reward", f.s_db, "--out", f.link_json, "--force"],
        "dangling-symlink": lambda f: ["learn-reward", f.s_db, "--out", f.dangling_json],
        "device": lambda f: ["learn-reward", f.s_db, "--out", f.fifo_json, "--force"],
    },
    "plot-reward --out": {
        "existing": lambda f: ["plot-reward", f.r_json, "--out", f.fig_png],
        "own-input": lambda f: ["plot-reward", f.r_json, "--out", f.r_json, "--force"],
        "symlink": lambda f: ["plot-reward", f.r_json, "--out", f.link_png, "--force"],
        "dangling-symlink": lambda f: ["plot-reward", f.r_json, "--out", f.dangling_png, "--force"],
        "device": lambda f: ["plot-reward", f.r_json, "--out", DEVICE, "--force"],
    },
    "train --out": {
        "own-input": lambda f: [*TRAIN, "--init-policy", f.s_db, "--out", f.s_db],
        "symlink": lambda f: [*TRAIN, "--out", f.link_db],
        "dangling-symlink": lambda f: [*TRAIN, "--out", f.dangling_db],
        "device": lambda f: [*TRAIN, "--out", DEVICE],
    },
    "reproduce --out": {
        "existing": lambda f: [*REPRODUCE, "--out", str(f.base / "theirs")],
        "own-input": lambda f: [*REPRODUCE, "--config", str(f.base / "own" / "c.toml"), "--out",
                                str(f.base / "own")],
        "symlink": lambda f: [*REPRODUCE, "--out", str(f.base / "linked")],
        "dangling-symlink": lambda f: [*REPRODUCE, "--out", str(f.base / "danglingdir")],
        "device": lambda f: [*REPRODUCE, "--out", DEVICE],
    },
    "demo --out": {
        "existing": lambda f: ["demo", "--out", str(f.base / "theirs")],
        "symlink": lambda f: ["demo", "--out", str(f.base / "linkdir")],
        "dangling-symlink": lambda f: ["demo", "--out", str(f.base / "danglingdir")],
        "device": lambda f: ["demo", "--out", DEVICE],
    },
    "export --out": {
        "existing": lambda f: ["export", f.s_db, "--dataset-id", "x-v0", "--out", f.text_txt],
        "symlink": lambda f: ["export", f.s_db, "--dataset-id", "x-v0", "--out", str(f.base / "linkdir")],
        "dangling-symlink": lambda f: ["export", f.s_db, "--dataset-id", "x-v0", "--out",
                                       str(f.base / "danglingdir")],
        "device": lambda f: ["export", f.s_db, "--dataset-id", "x-v0", "--out", DEVICE],
    },
}
#: What a refused existing output says where it is not "already exists".
EXISTING_SAYS = {"reproduce --out": "not made by soaprl reproduce", "demo --out": "not made by soaprl demo",
                 "export --out": "not a directory"}
OUT_CELLS = [(subject, c) for subject in OUT_TABLE for c in OUTPUT_CLASSES
             if (subject, c) not in OUTPUT_NOT_APPLICABLE]


def test_every_output_option_is_in_the_table() -> None:
    # Every cell is either tried or says why it does not apply.
    for subject, row in OUT_TABLE.items():
        for c in OUTPUT_CLASSES:
            assert (c in row) != ((subject, c) in OUTPUT_NOT_APPLICABLE), (subject, c)


@pytest.mark.parametrize(("subject", "bad"), OUT_CELLS, ids=[f"{s}|{c}" for s, c in OUT_CELLS])
def test_unsafe_output(out_files: Files, capsys, monkeypatch, subject: str, bad: str) -> None:
    if subject == "export --out":
        pytest.importorskip("minari")
    monkeypatch.chdir(out_files.base)
    argv = OUT_TABLE[subject][bad](out_files)
    before = _snapshot(out_files.base)
    device = os.stat(DEVICE)
    code, err = run(argv, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    says = EXISTING_SAYS.get(subject, OUTPUT_SAYS[bad]) if bad == "existing" else OUTPUT_SAYS[bad]
    if subject == "reproduce --out" and bad == "symlink":
        says = "symbolic link inside"
    assert says in lines[0], err
    after = _snapshot(out_files.base)
    assert sorted(after) == sorted(before), f"files added or removed: {set(after) ^ set(before)}"
    assert not [k for k in before if before[k] != after[k]], err
    now = os.stat(DEVICE)
    assert (now.st_ino, now.st_mode, now.st_rdev) == (device.st_ino, device.st_mode, device.st_rdev)
    beside = [p.name for p in Path(DEVICE).parent.iterdir() if p.name.startswith(("null.", ".null"))]
    assert not beside, f"files written beside the device: {beside}"


# --- single defects found by trying inputs as a new user would (each by its message) ----------

MOUNTAIN_CAR = str(Path(__file__).resolve().parents[1] / "examples" / "mountain_car" / "mountain_car.toml")


@pytest.fixture(scope="module")
def misc_files(out_files: Files) -> Files:
    b = out_files.base
    text = (b / "c.toml").read_text()
    assert 'a = "soap"' in text
    (b / "bad-claim.toml").write_text(text.replace('a = "soap"', 'a = "sooap"', 1))
    (b / "other-task.toml").write_text(text.replace('task = "cartpole"', f'task = "{b / "evil.toml"}"'))
    doc = json.loads((b / "r.json").read_text())
    from soaprl.policy import LinearPolicy
    from soaprl.task import get_task

    spec = get_task("cartpole").policy_features()
    import numpy as np

    LinearPolicy(spec, np.zeros((2, spec.n_features))).save(b / "two-rows.json")
    assert doc["kind"]
    folder = b / "scen"
    folder.mkdir()
    task = Path(MOUNTAIN_CAR)
    shutil.copy(task.parent / "controller.py", folder / "controller.py")
    (folder / "mc.toml").write_text(task.read_text().replace('name = "mountain-car"', 'name = "mc-bad"')
                                    .replace("goal_velocity = 0.02", "no_such_kwarg = 1"))
    return out_files


MISC: dict[str, tuple[Argv, str]] = {
    "--env seed=-1": (lambda f: [*TEACH, "--session", f.new_db, "--env", "seed=-1"], "--env seed"),
    "--env max_steps=0": (lambda f: ["teach", MOUNTAIN_CAR, "--session", f.new_db, "--env", "max_steps=0"],
                          "--env max_steps"),
    "reproduce TASK.toml": (lambda f: ["reproduce", MOUNTAIN_CAR, "--out", f.new_out], "ships no study"),
    "train sb3-sac --method cem": (lambda f: [*TRAIN, "--engine", "sb3-sac", "--method", "cem", "--out",
                                              f.new_db], "linear engine's policy search"),
    "train --init-policy two rows": (lambda f: [*TRAIN, "--init-policy", f.two_rows_json, "--out", f.new_db],
                                     "weight rows"),
    "plot-reward --fixed nan": (lambda f: ["plot-reward", f.r_json, "--out", f.new_png, "--fixed",
                                           "thetadot=nan"], "finite"),
    "claim of an unknown curve": (lambda f: [*REPRODUCE, "--config", f.bad_claim_toml, "--out", f.new_out],
                                  "names curve 'sooap'"),
    "config naming another task file": (lambda f: [*REPRODUCE, "--config", f.other_task_toml, "--out",
                                                   f.new_out], "is code"),
    "scenario make_kwargs": (lambda f: ["teach", str(f.base / "scen" / "mc.toml"), "--session", f.new_db],
                             "scenarios.steep-goal.make_kwargs"),
    "teach --resume --criterion": (lambda f: ["teach", "cartpole", "--resume", f.s_db, "--criterion",
                                              "steady"], "(the session has the default)"),
    "teach --resume of a used budget": (lambda f: ["teach", "cartpole", "--resume", f.s_db],
                                        "finished when it used its budget of 2 episodes"),
    "teach --max-episodes huge": (lambda f: [*TEACH, "--session", f.new_db, "--max-episodes", str(10**12)],
                                  "more than soaprl allows"),
}


@pytest.mark.parametrize("case", sorted(MISC))
def test_misc_bad_input(misc_files: Files, capsys, monkeypatch, case: str) -> None:
    monkeypatch.chdir(misc_files.base)
    make, says = MISC[case]
    before = _snapshot(misc_files.base)
    code, err = run(make(misc_files), capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert says in lines[0], err
    after = _snapshot(misc_files.base)
    assert sorted(after) == sorted(before), f"files added or removed: {set(after) ^ set(before)}"
    assert not [k for k in before if before[k] != after[k]]
