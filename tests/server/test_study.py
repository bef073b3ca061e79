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
    (lambda t: t.replace("episodes = 3", "episodes = 0"), "episodes must be >= 1"),
    (lambda t: t.replace('name = "slow"', 'name = "fast"'), "distinct"),
    (lambda t: t.replace("speed = 4.0", "speed = -1", 1), "speed must be in"),
    (lambda t: t + "[[question]]\nid = \"comments\"\ntext = \"again\"\n", "distinct"),
    (lambda t: t.replace("[study]", "[study\n"), "not a valid TOML"),
    (lambda t: t + "[keys]\nleft = \"nosuchkey\"\n", "unknown key name"),
    (lambda t: t + "[keys]\nsideways = \"a\"\n", "unknown action"),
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
