"""`soaprl learn-reward`, `soaprl plot-reward` and `inspect` of rewards, in subprocesses."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from soaprl.objectives.describe import describe_reward
from soaprl.objectives.reward import LinearReward
from soaprl.store.sessions import SessionWriter


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "soaprl", *args], capture_output=True, text=True, timeout=120,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *words: str) -> None:
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    teaching = pytest.importorskip("soaprl.teaching")
    d = tmp_path_factory.mktemp("sessions")
    first = teaching.teach(teaching.TeachConfig(seed=0, max_episodes=3), d / "run1.db")
    teaching.teach(
        teaching.TeachConfig(seed=1, max_episodes=3,
                             env_options={"init_state": [0.0, 0.0, 0.0, -0.6]}),
        d / "run2.db", init_reward=first.reward,
    )
    teaching.teach(teaching.TeachConfig(seed=2, max_episodes=1), d / "single.db")
    shutil.copy(d / "run1.db", d / "nan.db")
    with sqlite3.connect(d / "nan.db") as conn:
        conn.execute("UPDATE steps SET state = '[NaN, 0.0, 0.0, 0.0]' WHERE episode = 1 AND t = 2")
    shutil.copy(d / "run1.db", d / "other.db")
    # A session of another task (the meta rewritten the way soaprl writes it, checksum and all).
    writer = SessionWriter.append_to(d / "other.db")
    writer.record_meta("task", "visual-servo")
    writer.close()
    (d / "junk.db").write_text("not a database")
    return {p.stem: p for p in d.glob("*.db")} | {"dir": d}


@pytest.mark.parametrize("method", ["soap", "reirl", "reirlp", "perceptron", "bt"])
def test_learn_reward_json(files, method: str) -> None:
    out = files["dir"] / f"{method}.json"
    proc = run("learn-reward", str(files["run1"]), str(files["run2"]), "--method", method,
               "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)  # exactly one JSON object on stdout
    assert summary["method"] == method and summary["out"] == str(out)
    reward = LinearReward.load(out, task="cartpole")
    assert reward.method == method and len(reward.sessions) == 2
    described = describe_reward(out)
    assert described["method"] == method and described["spec_matches_task"] is True
    assert described["epic_to_baseline"] is None or 0 <= described["epic_to_baseline"] <= 1
    json.dumps(described, allow_nan=False)
    if method in ("reirl", "reirlp"):
        # REIRL's diagnostics: on the CLI's JSON, in the file, and in inspect's output.
        d = summary["diagnostics"]
        assert d == reward.config["diagnostics"] == described["diagnostics"]
        assert isinstance(d["primal_feasible"], bool) and d["iterations"] >= 0
        assert d["ess_per_iteration"][0][0] == 0 and np.isfinite(d["subgradient_norm"])
        shown = run("inspect", str(out))
        assert shown.returncode == 0 and "effective sample size" in shown.stdout, shown.stderr
    else:
        assert summary["diagnostics"] is None and "diagnostics" not in described


def test_soap_file_equals_the_online_reward(files) -> None:
    from soaprl.store.sessions import read_session

    out = files["dir"] / "soap-check.json"
    assert run("learn-reward", str(files["run1"]), str(files["run2"]), "--out", str(out)
               ).returncode == 0
    online = read_session(files["run2"]).weights[-1]
    np.testing.assert_array_equal(LinearReward.load(out).w, online)


@pytest.mark.parametrize(
    "case, words",
    [
        ("unknown-method", ("unknown method", "reirlp")),
        ("missing", ("no such session file",)),
        ("junk", ("not an SQLite file",)),
        ("single", ("at least two",)),
        ("mixed", ("different tasks",)),
        ("nan", ("episode 1", "corrupt")),
        ("no-sessions", ()),
    ],
)
def test_learn_reward_bad_input(files, case: str, words: tuple[str, ...]) -> None:
    out = str(files["dir"] / "bad.json")
    args = {
        "unknown-method": [str(files["run1"]), "--method", "maxent"],
        "missing": [str(files["dir"] / "nope.db")],
        "junk": [str(files["junk"])],
        "single": [str(files["single"])],
        "mixed": [str(files["run1"]), str(files["other"])],
        "nan": [str(files["nan"])],
        "no-sessions": [],
    }[case]
    assert_one_line_error(run("learn-reward", *args, "--out", out), *words)
    assert not Path(out).exists()


def test_plot_reward(files) -> None:
    reward = files["dir"] / "plot-src.json"
    assert run("learn-reward", str(files["run1"]), "--out", str(reward)).returncode == 0
    png = files["dir"] / "landscape.png"
    proc = run("plot-reward", str(reward), "--dims", "theta,x", "--out", str(png), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["out"] == str(png) and png.stat().st_size > 0
    assert_one_line_error(
        run("plot-reward", str(reward), "--dims", "theta,phi", "--out", str(png)), "phi"
    )
    assert_one_line_error(
        run("plot-reward", str(reward), "--fixed", "xdot", "--out", str(png)), "--fixed"
    )


def test_learn_reward_draws_an_ensemble_and_refuses_one_where_nothing_resamples(files, tmp_path):
    out = tmp_path / "ens.json"
    proc = run("learn-reward", str(files["run1"]), "--method", "bt", "--ensemble", "8",
               "--ensemble-seed", "3", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["ensemble"] == 8
    reward = LinearReward.load(out)
    assert reward.ensemble.shape[0] == 8 and reward.config["ensemble"]["seed"] == 3
    assert describe_reward(out)["ensemble"] == {"members": 8, "seed": 3}
    for argv, words in (
            (["--method", "reirl", "--ensemble", "8"], "not comparisons"),
            (["--ensemble", "1"], "at least 2"),
            (["--ensemble", "8", "--ensemble-seed", "-1"], "--ensemble-seed")):
        bad = tmp_path / "bad.json"
        assert_one_line_error(run("learn-reward", str(files["run1"]), *argv, "--out", str(bad)),
                              *words.split("|"))
        assert not bad.exists()
