"""Guarantees beyond the bad-input table: one writer per session, reading runs no code, the
Python API's argument checks (see docs/troubleshooting.md, "What soaprl guarantees")."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

import soaprl
from soaprl.cli.main import main
from soaprl.errors import SoaprlError
from soaprl.store.sessions import SessionWriter, read_session
from tests.conftest import assert_one_line_error, run_cli

REPO = Path(__file__).resolve().parents[1]
PENDULUM = REPO / "examples" / "pendulum"


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return int(stop.value.code or 0), capsys.readouterr().err


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory) -> Path:
    """A cart-pole session of one episode with budget left (the second one dropped)."""
    d = tmp_path_factory.mktemp("unfinished")
    soaprl.teach("cartpole", session=d / "full.db", max_episodes=3, seed=0)
    path = d / "s.db"
    shutil.copy(d / "full.db", path)
    with sqlite3.connect(path) as conn:
        conn.execute("DELETE FROM steps WHERE episode >= 1")
        conn.execute("DELETE FROM episodes WHERE idx >= 1")
        conn.execute("DELETE FROM answers WHERE episode >= 1")  # schema 3 keeps them apart
    conn.close()
    assert len(read_session(path).episodes) == 1 and not read_session(path).episodes[0].green_light
    return path


def test_a_second_writer_of_a_session_is_refused_with_a_clear_line(unfinished, tmp_path, capsys):
    path = tmp_path / "s.db"
    shutil.copy(unfinished, path)
    before = read_session(path).content_hash
    holder = SessionWriter.append_to(path)  # another `teach --resume` teaching into it now
    try:
        code, err = _run(["teach", "cartpole", "--resume", str(path)], capsys)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert code == 2 and len(lines) == 1 and "another process is teaching into this session" in err
        with pytest.raises(SoaprlError, match="another process"):
            SessionWriter.append_to(path)
    finally:
        holder.close()
    assert read_session(path).content_hash == before  # (the holder's journal mode changes the header)
    code, err = _run(["teach", "cartpole", "--resume", str(path), "--reward-out",
                      str(tmp_path / "r.json")], capsys)
    assert code == 0, err  # the lock went with its writer
    assert len(read_session(path).episodes) >= 2
    assert not list(tmp_path.glob("s.db-*")), "a -wal/-shm left beside the session"


# --- reading runs no code ---------------------------------------------------------------------

TRAP = '''
import pathlib
pathlib.Path({marker!r}).write_text("the task file's code ran")
'''


@pytest.fixture(scope="module")
def trapped(tmp_path_factory) -> tuple[Path, Path, Path]:
    """A pendulum session whose task folder's module, edited since, writes a marker on import."""
    d = tmp_path_factory.mktemp("trapped")
    folder = d / "task"
    shutil.copytree(PENDULUM, folder, ignore=shutil.ignore_patterns("__pycache__", "runs"))
    task_file = folder / "pendulum.toml"
    run = run_cli("teach", str(task_file), "--max-episodes", "1", "--env", "max_steps=20",
                  "--session", str(d / "s.db"), cwd=d)
    assert run.returncode == 0, run.stderr
    marker = d / "ran.txt"
    controller = folder / "controller.py"
    controller.write_text(TRAP.format(marker=str(marker)) + controller.read_text())
    return d / "s.db", task_file, marker


@pytest.mark.parametrize("argv", [["inspect"], ["inspect", "--verify"], ["inspect", "--json"],
                                  ["learn-reward", "--out", "{out}"],
                                  ["export", "--dataset-id", "x-v0", "--out", "{out}"]],
                         ids=["inspect", "verify", "json", "learn-reward", "export"])
def test_reading_a_session_never_runs_the_task_files_code(trapped, tmp_path, argv):
    session, task_file, marker = trapped
    args = [a.replace("{out}", str(tmp_path / ("o.json" if argv[0] == "learn-reward" else "ds")))
            for a in argv]
    proc = run_cli(args[0], str(session), *args[1:], cwd=tmp_path)
    assert not marker.exists(), "a command ran code found through a path inside the session"
    if argv[0] == "inspect":
        assert proc.returncode == 0, proc.stderr
        assert "ok" in proc.stdout  # the recorded task file's bytes still match (hashed, not run)
    elif argv[0] == "export" and "No module named 'minari'" in proc.stderr:
        pytest.skip("minari is not installed")
    else:
        assert_one_line_error(proc)
        assert proc.returncode == 2 and "is code" in proc.stderr and f"--task {task_file}" in proc.stderr
        assert not any(tmp_path.iterdir())


# --- the Python API ---------------------------------------------------------------------------

BAD_TEACH = {
    "seed=-1": {"seed": -1}, "seed='x'": {"seed": "x"}, "seed=1.5": {"seed": 1.5},
    "seed=True": {"seed": True}, "max_episodes='3'": {"max_episodes": "3"},
    "max_episodes=0": {"max_episodes": 0}, "max_episodes=10**12": {"max_episodes": 10**12},
    "teacher=None": {"teacher": None}, "teacher='nobody'": {"teacher": "nobody"},
    "env_options=[1, 2]": {"env_options": [1, 2]}, "soap_alpha=nan": {"soap_alpha": float("nan")},
}


@pytest.mark.parametrize("name", sorted(BAD_TEACH))
def test_teach_refuses_bad_arguments_in_one_line(tmp_path, name):
    with pytest.raises(SoaprlError) as caught:
        soaprl.teach("cartpole", session=tmp_path / "s.db", **BAD_TEACH[name])
    assert "\n" not in str(caught.value)
    assert not any(tmp_path.iterdir())


def test_learned_reward_wrappers_refuse_what_does_not_fit(tmp_path):
    import gymnasium as gym

    pendulum = soaprl.get_task(PENDULUM / "pendulum.toml")
    mountain = soaprl.get_task(REPO / "examples" / "mountain_car" / "mountain_car.toml")
    spec = pendulum.reward_features()
    reward = soaprl.LinearReward(spec=spec, w=np.zeros(spec.n_features), task="pendulum", method="soap")
    env = mountain.make_env()
    with pytest.raises(SoaprlError, match="expected a LinearReward"):
        soaprl.LearnedReward(env, None)
    with pytest.raises(SoaprlError, match="for task 'pendulum'"):
        soaprl.LearnedReward(env, reward)
    with pytest.raises(SoaprlError, match="expected a Env"):
        soaprl.LearnedReward(None, reward)
    assert isinstance(soaprl.LearnedReward(pendulum.make_env(), reward), gym.Wrapper)
    pytest.importorskip("stable_baselines3")
    with pytest.raises(SoaprlError, match="expected a VecEnv"):
        soaprl.LearnedRewardVecEnv(None, reward)


def test_loading_a_task_file_keeps_soaprl_gym_task_callable():
    from soaprl.taskfile import load_task_file

    load_task_file(PENDULUM / "pendulum.toml")
    task = soaprl.gym_task("tiny", "Pendulum-v1", controller=lambda s: np.array([0.0]),
                           policy_features={"dims": [0, 1], "lows": [-1, -1], "highs": [1, 1],
                                            "counts": [3, 3]}, success_return=-100.0)
    assert task.name == "tiny"


@pytest.mark.parametrize("bad", ["a\x00b", "a\nb", "tab\there", " padded"])
def test_a_task_name_with_control_characters_is_refused(bad):
    with pytest.raises(SoaprlError, match="control characters"):
        soaprl.gym_task(bad, "Pendulum-v1", controller=lambda s: np.array([0.0]),
                        policy_features={"dims": [0], "lows": [-1], "highs": [1], "counts": [3]},
                        success_return=-100.0)


def test_train_refuses_a_method_its_engine_ignores_and_huge_sizes():
    with pytest.raises(SoaprlError, match="linear engine's policy search"):
        soaprl.train("cartpole", engine="sb3-sac", method="cem", episodes=2)
    for size in ({"max_steps": 10**12}, {"episodes": 10**12}, {"runs": 10**12}, {"max_steps": 0}):
        with pytest.raises(SoaprlError, match="max_steps|episodes|runs"):
            soaprl.train("cartpole", **size)


def test_a_policy_json_with_bad_bounds_is_refused(tmp_path):
    import json

    spec = soaprl.get_task("cartpole").policy_features()
    path = soaprl.LinearPolicy(spec).save(tmp_path / "p.json")
    doc = json.loads(path.read_text())
    for low, high in ((1.0, -1.0), (float("-inf"), 1.0), ("-1", 1.0)):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**doc, "low": low, "high": high}))
        with pytest.raises(SoaprlError, match="bounds"):
            soaprl.LinearPolicy.load(bad)


def test_a_reward_with_null_or_string_weights_is_refused(tmp_path):
    import json

    spec = soaprl.get_task("cartpole").reward_features()
    path = soaprl.LinearReward(spec=spec, w=np.zeros(spec.n_features), task="cartpole",
                               method="soap").save(tmp_path / "r.json")
    doc = json.loads(path.read_text())
    for w in (None, ["1.0"] * spec.n_features, "1"):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**doc, "w": w}))
        with pytest.raises(SoaprlError, match="w must be a list of numbers"):
            soaprl.LinearReward.load(bad)
