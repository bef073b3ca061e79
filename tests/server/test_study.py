"""Study files are strict, assignment is counterbalanced and recorded, bad input is one line."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from soaprl.errors import SoaprlError
from soaprl.server.store import StudyStore
from soaprl.server.study import load_study
from tests.server.conftest import ROOT, STUDY, write_study


def test_a_study_file_is_read_and_checked(tmp_path):
    study = load_study(write_study(tmp_path))
    assert study.name == "pilot" and [c.name for c in study.conditions] == ["fast", "slow"]
    assert [q.id for q in study.questions][:6] == ["tlx_mental", "tlx_physical", "tlx_temporal",
                                                    "tlx_performance", "tlx_effort", "tlx_frustration"]
    assert study.questions[-1].kind == "text" and len(study.source_hash) == 64


@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace("nasa_tlx = true", "nasa_tlx = true\ntypo = 1"), "unknown key 'typo'"),
    (lambda t: t.replace('name = "cartpole"', 'name = "no-such-task"'), "unknown task"),
    (lambda t: t.replace("episodes = 3", "episodes = 0"), r"episodes must be in 1\.\.10000, got 0"),
    (lambda t: t.replace("episodes = 3", "episodes = 1000000000000"), r"episodes must be in 1\.\.10000"),
    (lambda t: t.replace("participants = 2", "participants = 10000000"),
     r"participants must be in 1\.\.100000, got 10000000"),
    (lambda t: t.replace("participants = 2", "participants = 0"), r"participants must be in 1\.\."),
    (lambda t: t.replace("[[condition]]", '[[task]]\nname = "cartpole"\nepisodes = 2\n\n[[condition]]', 1),
     "task 'cartpole' is already listed"),
    (lambda t: t.replace('name = "slow"', 'name = "fast"'), "distinct"),
    (lambda t: t.replace("speed = 4.0", "speed = -1", 1), "speed must be in"),
    (lambda t: t + "[[question]]\nid = \"comments\"\ntext = \"again\"\n", "distinct"),
    (lambda t: t.replace("[study]", "[study\n"), "not a valid TOML"),
    (lambda t: t + "[keys]\nleft = \"nosuchkey\"\n", "unknown key name"),
    (lambda t: t + "[keys]\nsideways = \"a\"\n", "unknown action"),
    (lambda t: t.replace("episodes = 3", 'episodes = 3\npolicy = "cnn"'), "expected linear or mlp"),
    (lambda t: t.replace("episodes = 3", "episodes = 3\nneural = { hidden = [8] }"),
     "settings of the mlp policy"),
    (lambda t: t.replace("episodes = 3", 'episodes = 3\npolicy = "mlp"\nneural = { hiden = [8] }'),
     "unknown setting 'hiden'"),
    (lambda t: t.replace("episodes = 3", 'episodes = 3\npolicy = "mlp"\nneural = { hidden = 8 }'),
     "hidden must be a list"),
    (lambda t: t.replace("episodes = 3",
                         'episodes = 3\npolicy = "mlp"\nneural = { error_magnitude = -1 }'),
     "D-COACH needs error_magnitude"),
    (lambda t: t.replace("episodes = 3",
                         'episodes = 3\npolicy = "mlp"\nneural = { learning_rate = "fast" }'),
     "learning_rate must be a number"),
])
def test_a_bad_study_file_is_refused_in_one_line(tmp_path, edit, words):
    path = tmp_path / "study.toml"
    path.write_text(edit(STUDY.format(participants=2, episodes=3, speed=4.0)))
    with pytest.raises(SoaprlError, match=words) as err:
        load_study(path)
    assert "\n" not in str(err.value)


def test_a_study_rebinds_keys_as_the_window_does(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(participants=1, episodes=1, speed=1.0) + '[keys]\nleft = ["a", "left"]\n')
    from soaprl.teachers.keys import key_code

    assert load_study(path).keymap().action_of(key_code("a")) == "left"


def test_assignment_is_counterbalanced(tmp_path):
    text = STUDY.format(participants=4, episodes=3, speed=1.0).replace(
        '[[condition]]\nname = "fast"', '[[task]]\nname = "visual-servo"\nepisodes = 2\n\n'
                                         '[[condition]]\nname = "fast"')
    path = tmp_path / "study.toml"
    path.write_text(text)
    study = load_study(path)
    plan = [(c.name, [t.ref for t in tasks]) for c, tasks in map(study.assign, range(4))]
    assert plan == [("fast", ["cartpole", "visual-servo"]), ("slow", ["cartpole", "visual-servo"]),
                    ("fast", ["visual-servo", "cartpole"]), ("slow", ["visual-servo", "cartpole"])]


def test_the_store_keeps_hashes_not_tokens(tmp_path):
    store = StudyStore(str(tmp_path / "study.db"), "pilot")
    store.add_participant("secret-token", "fast", ["cartpole"])
    assert store.participant("secret-token")["condition"] == "fast"
    assert store.participant("other") is None
    assert b"secret-token" not in (tmp_path / "study.db").read_bytes()
    with pytest.raises(SoaprlError, match="belongs to study"):
        StudyStore(str(tmp_path / "study.db"), "another")


def _soaprl(*args):
    return subprocess.run([sys.executable, "-m", "soaprl", *args], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, timeout=120)


def test_serve_and_export_refuse_bad_input_in_one_line(tmp_path):
    import socket

    taken = socket.create_server(("127.0.0.1", 0))
    port = taken.getsockname()[1]
    for args in (["serve", str(write_study(tmp_path)), "--port", str(port), "--root",
                  str(tmp_path / "r")],
                 ["serve", str(tmp_path / "missing.toml")],
                 ["serve", str(write_study(tmp_path)), "--port", "0"],
                 ["study", "export", str(write_study(tmp_path)), "-o", str(tmp_path / "out"),
                  "--root", str(tmp_path / "nothing")]):
        proc = _soaprl(*args)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    taken.close()


def test_raising_participants_and_restarting_adds_links_and_nothing_else_may_change(tmp_path):
    from soaprl.server.run import open_state
    from tests.server.conftest import ADMIN

    study = write_study(tmp_path, participants=2)
    root = tmp_path / "root"
    state, links, _ = open_state(study, None, root, ADMIN, "http://localhost:1")
    assert len(links) == 2
    state.store.close()
    study.write_text(study.read_text().replace("participants = 2", "participants = 5"))
    state, links, _ = open_state(study, None, root, ADMIN, "http://localhost:1")
    assert len(links) == 3 and state.store.count() == 5
    assert len((root / "links.txt").read_text().split()) == 5
    state.store.close()
    for edit, words in ((("participants = 5", "participants = 3"), "can only be raised"),
                        (("episodes = 3", "episodes = 4"), "changed since participants joined")):
        changed = tmp_path / "changed.toml"
        changed.write_text(study.read_text().replace(*edit))
        with pytest.raises(SoaprlError, match=words):
            open_state(changed, None, root, ADMIN, "http://localhost:1")


@pytest.mark.parametrize("token", ["", "short", "x" * 15, " " * 20])
def test_an_admin_token_shorter_than_16_characters_is_refused(tmp_path, token):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    root = tmp_path / "root"
    proc = _soaprl("serve", str(write_study(tmp_path)), "--port", str(port), "--root", str(root),
                   "--admin-token", token)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "at least 16 characters" in lines[0], proc.stderr
    assert not root.exists()  # nothing made


def test_a_db_password_is_never_printed(tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens there: the connection fails
    url = f"postgresql://soaprl:hunter2-secret@127.0.0.1:{port}/study"
    for args in (["serve", str(write_study(tmp_path)), "--port", str(port + 1 if port < 65535 else 1),
                  "--root", str(tmp_path / "r"), "--db", url],
                 ["study", "export", str(write_study(tmp_path)), "--db", url, "-o", str(tmp_path / "o")]):
        proc = _soaprl(*args)
        assert proc.returncode == 2, proc.stderr
        assert "hunter2-secret" not in proc.stderr + proc.stdout and "***" in proc.stderr, proc.stderr


# --- every file option goes through the one output check -------------------------------------

def _make_bad(case, path, tmp_path):
    """Put the offending thing of ``case`` at ``path`` (or return the text to pass instead)."""
    import sqlite3

    from soaprl.store.results import ResultsStore
    from soaprl.store.sessions import SessionWriter

    if case == "session":
        SessionWriter.create(path, {"task": "cartpole"}).close()
    elif case == "results":
        ResultsStore(path).close()
    elif case == "symlink":
        target = tmp_path / "target.txt"
        target.write_text("someone's file\n")
        path.symlink_to(target)
    elif case == "dangling":
        path.symlink_to(tmp_path / "nowhere" / "x")
    elif case == "directory":
        path.mkdir()
        (path / "notes.txt").write_text("keep me\n")
    elif case == "foreign":
        with sqlite3.connect(path) as conn:
            conn.execute("CREATE TABLE orders (id INTEGER)")
        conn.close()
    elif case == "device":
        return "/dev/full"
    elif case == "scheme":
        return "mysql://admin:pw@dbhost/study"
    return str(path)


def _tree(folder):
    out = {}
    for here, dirs, files in os.walk(folder):
        for name in dirs + files:
            p = os.path.join(here, name)
            st = os.lstat(p)
            out[os.path.relpath(p, folder)] = (st.st_mode, st.st_size, st.st_mtime_ns,
                                               os.readlink(p) if os.path.islink(p) else None)
    return out


CASES = ["session", "results", "symlink", "dangling", "device", "directory", "foreign", "scheme"]
OPTIONS = ["serve --db", "serve --root", "serve links.txt", "export --db", "export --root", "export -o"]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("option", OPTIONS)
def test_every_file_option_refuses_what_is_not_its_own_store(tmp_path, option, case):
    import socket

    if option == "serve links.txt" and case in ("device", "scheme"):
        pytest.skip("links.txt is a name inside --root: a device or URL cannot be put there")
    study = write_study(tmp_path)
    root = tmp_path / "root"
    bad_path = tmp_path / "bad"
    if option == "serve links.txt":
        root.mkdir()
        bad = _make_bad(case, root / "links.txt", tmp_path)
    else:
        bad = _make_bad(case, bad_path, tmp_path)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    command, flag = option.split(" ")
    if command == "serve":
        args = ["serve", str(study), "--port", str(port), "--admin-token", "x" * 16]
        args += {"--db": ["--root", str(root), "--db", bad], "--root": ["--root", bad],
                 "links.txt": ["--root", str(root)]}[flag]
    else:
        args = ["study", "export", str(study)]
        args += {"--db": ["--db", bad, "-o", str(tmp_path / "out"), "--root", str(root)],
                 "--root": ["--root", bad, "-o", str(tmp_path / "out")],
                 "-o": ["-o", bad, "--root", str(root)]}[flag]
    before = _tree(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "soaprl", *args], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, timeout=120,
                          cwd=tmp_path)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert "pw@" not in proc.stderr
    after = _tree(tmp_path)
    assert after == before, set(after) ^ set(before)
    assert not os.path.exists("/dev/full-journal")
