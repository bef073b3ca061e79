"""`soaprl teach` and `soaprl inspect` from the command line, including bad input."""

import json
import sqlite3

import pytest

from tests.conftest import assert_one_line_error


def test_teach_json_summary_and_inspect(cli, tmp_path):
    session = tmp_path / "s.db"
    proc = cli("teach", "cartpole", "--teacher", "noisy", "--seed", "3", "--session", str(session),
               "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in ("episodes", "episode_lengths", "solved", "session", "reward"):
        assert key in summary
    assert summary["solved"] and summary["episode_lengths"][-1] == 5000
    assert summary["episodes"] == len(summary["episode_lengths"]) <= 40
    assert proc.stderr.count("episode") >= summary["episodes"]
    reward = json.loads(open(summary["reward"]).read())
    assert reward["kind"] == "soaprl-linear-reward" and reward["task"] == "cartpole"
    assert reward["sessions"] and "soaprl_version" in reward
    info = cli("inspect", str(session), "--json")
    assert info.returncode == 0, info.stderr
    data = json.loads(info.stdout)
    assert data["episodes"] == summary["episodes"] and data["finished"]


@pytest.mark.parametrize(
    "args",
    [
        ["teach", "bicycle"],
        ["teach", "cartpole", "--teacher", "expert"],
        ["teach", "cartpole", "--init-state", "0,0,zero,0"],
        ["teach", "cartpole", "--init-state", "0,0,0"],
        ["teach", "cartpole", "--init-state", "0,0,nan,0"],
        ["teach", "cartpole", "--init-state", "0,inf,0,0"],
        ["teach", "cartpole", "--env", "masspole=0"],
        ["teach", "cartpole", "--env", "masscart=-2"],
        ["teach", "cartpole", "--env", "wheels=4"],
        ["teach", "cartpole", "--max-episodes", "0"],
        ["teach", "cartpole", "--frobnicate"],
    ],
)
def test_bad_teach_input(cli, tmp_path, args):
    proc = cli(*args, "--session", str(tmp_path / "s.db"))
    assert_one_line_error(proc)
    assert not (tmp_path / "s.db").exists()


def _session(cli, tmp_path):
    path = tmp_path / "good.db"
    proc = cli("teach", "cartpole", "--teacher", "oracle", "--max-episodes", "3",
               "--session", str(path))
    assert proc.returncode == 0, proc.stderr
    return path


def test_bad_session_and_reward_files(cli, tmp_path):
    good = _session(cli, tmp_path)
    before = good.read_bytes()
    trunc = tmp_path / "trunc.db"
    trunc.write_bytes(before[:1000])
    notdb = tmp_path / "notdb.db"
    notdb.write_text("not a database")
    newer = tmp_path / "newer.db"
    newer.write_bytes(before)
    with sqlite3.connect(newer) as conn:
        conn.execute("UPDATE meta SET value = '7' WHERE key = 'schema_version'")
    for path in (trunc, notdb, newer):
        assert_one_line_error(cli("inspect", str(path)))
        assert_one_line_error(cli("teach", "cartpole", "--init-policy", str(path),
                                  "--session", str(tmp_path / "x.db")))
        assert_one_line_error(cli("teach", "cartpole", "--resume", str(path)))
    # A reward whose feature spec does not fit the task.
    bad_reward = tmp_path / "r.json"
    reward = json.loads(good.with_suffix(".reward.json").read_text())
    reward["spec"]["centers"][0] = [0.0, 1.0]
    reward["w"] = reward["w"][:128]
    bad_reward.write_text(json.dumps(reward))
    proc = cli("teach", "cartpole", "--init-reward", str(bad_reward), "--session", str(tmp_path / "y.db"))
    assert_one_line_error(proc)
    assert "feature spec" in proc.stderr
    assert good.read_bytes() == before  # nothing recorded was touched
