"""The last tracebacks and misleading messages, each now one line (issue 27), by class.

Every reproducer runs the command in-process (or as the process, where stdout's file
descriptor matters) and asserts one ``error:`` line and exit 2 (an interruption: one
``interrupted:`` line and 130), and that nothing changed: no file written, moved or left.

Classes: task code raising what is not an Exception; a pool worker that dies; numbers out of
range where they enter (a preference of 10**400, reward weights of 1e308, a scale given as
text); nesting beyond the limit in every TOML and JSON loader; a task function's output and
working directory (stdout while ``--json``, ``os.chdir``); reproduce's config paths and task
names; inputs that are devices; output file names ending with ``/``; numpy's warnings.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from soaprl.cli.main import main
from soaprl.errors import SoaprlError

CONTROLLER = '''
import os
import numpy as np


def ok(state):
    return np.array([-2.0 * state[2]])


def solved(episode):
    return False


def bad(*args):
    {body}
'''

TASK = '''name = "tiny-pendulum"
env = "Pendulum-v1"
controller = "{controller}"
success = "ctl:solved"
max_steps = 30
{extra}
[policy_features]
dims = [0, 1, 2]
lows = [-1.0, -1.0, -8.0]
highs = [1.0, 1.0, 8.0]
counts = [3, 3, 3]
'''


def _task(folder: Path, body: str = "return None", *, controller: str = "ctl:ok", extra: str = "") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "ctl.py").write_text(CONTROLLER.format(body=body))
    path = folder / "task.toml"
    path.write_text(TASK.format(controller=controller, extra=extra))
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    got = capsys.readouterr()
    return int(stop.value.code or 0), got.out, got.err


def _one_error(code: int, err: str, says: str = "") -> str:
    """Exit 2 and one ``error:`` line, the last (progress lines of the work before may come first)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert code == 2, err
    assert len(errors) == 1 and lines[-1] == errors[0] and "Traceback" not in err, err
    assert says in errors[0], err
    return errors[0]


def _teach(task: Path, folder: Path, episodes: int = 3) -> list[str]:
    return ["teach", str(task), "--max-episodes", str(episodes), "--session", str(folder / "s.db")]


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if "__pycache__" not in p.parts}


# --- task code raising what is not an Exception --------------------------------------------------

@pytest.mark.parametrize("raised", ["GeneratorExit('g')", "BaseException('b')"])
@pytest.mark.parametrize("where", ["controller", "preference", "state"])
def test_a_task_function_raising_a_base_exception_is_one_line(tmp_path, capsys, raised: str,
                                                              where: str) -> None:
    extra = f'{where} = "ctl:bad"' if where != "controller" else ""
    task = _task(tmp_path / "t", f"raise {raised}", extra=extra,
                 controller="ctl:bad" if where == "controller" else "ctl:ok")
    before = _files(tmp_path)
    code, _, err = _run(_teach(task, tmp_path), capsys)
    line = _one_error(code, err, where)
    assert raised.split("(")[0] in line
    assert _files(tmp_path) - before <= {"s.db"}  # only episodes finished before the error


def test_a_task_functions_keyboard_interrupt_is_an_interruption(tmp_path, capsys) -> None:
    task = _task(tmp_path / "t", "raise KeyboardInterrupt", controller="ctl:bad")
    before = _files(tmp_path)
    code, _, err = _run(_teach(task, tmp_path), capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 130 and len(lines) == 1 and lines[0].startswith("interrupted: "), err
    assert _files(tmp_path) == before


# --- a pool worker that dies ---------------------------------------------------------------------

DIE_IN_WORKER = '''import multiprocessing
    if multiprocessing.parent_process() is not None and not os.path.exists(os.environ["SOAPRL_TEST_LIVE"]):
        os._exit(3)
    return False'''


@pytest.mark.processes(2)
@pytest.mark.timeout(400)
def test_a_dead_worker_is_one_line_and_the_run_resumes(tmp_path, capsys, monkeypatch) -> None:
    task = _task(tmp_path / "t", DIE_IN_WORKER, extra='failure = "ctl:bad"')
    monkeypatch.setenv("SOAPRL_TEST_LIVE", str(tmp_path / "live"))
    out = tmp_path / "results.db"
    argv = ["train", str(task), "--runs", "2", "--episodes", "2", "--workers", "2", "--out", str(out)]
    code, _, err = _run(argv, capsys)
    line = _one_error(code, err, "a worker process died while running job")
    assert "run the same command again" in line and "kept" in line
    (tmp_path / "live").touch()  # the workers live now: the same command finishes the runs
    code, _, err = _run([*argv, "--json"], capsys)
    assert code == 0, err


# --- numbers out of range where they enter -------------------------------------------------------

def test_a_preference_beyond_floats_is_one_line(tmp_path, capsys) -> None:
    task = _task(tmp_path / "t", "return 10**400", extra='preference = "ctl:bad"')
    code, _, err = _run(_teach(task, tmp_path), capsys)
    _one_error(code, err, "preference")


@pytest.fixture(scope="module")
def reward(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("reward")
    with pytest.raises(SystemExit):
        main(["teach", "cartpole", "--max-episodes", "2", "--session", str(folder / "s.db")])
    return json.loads((folder / "s.reward.json").read_text())


@pytest.mark.parametrize(("change", "says"), [
    ({"w": "huge"}, "reward weights too large"),
    ({"scale": "1"}, "scale must be a number"),
    ({"scale": 1e300, "w": "ones"}, "reward weights too large"),
])
def test_reward_numbers_out_of_range_are_refused_before_training(tmp_path, capsys, reward, change: dict,
                                                                 says: str) -> None:
    body = {**reward, **change}
    if isinstance(body["w"], str):
        body["w"] = [1e308 if body["w"] == "huge" else 1.0] * len(reward["w"])
    path = tmp_path / "r.json"
    path.write_text(json.dumps(body))
    before = _files(tmp_path)
    code, _, err = _run(["train", "cartpole", "--reward", str(path), "--runs", "1", "--episodes", "2",
                         "--workers", "1", "--out", str(tmp_path / "results.db")], capsys)
    _one_error(code, err, says)
    assert _files(tmp_path) == before  # no results file, empty or not


# --- nesting limits in every TOML and JSON loader -------------------------------------------------

DEEP = 3000


def _deep_toml(key: str = "x") -> str:
    return f"{key} = " + "[" * DEEP + "]" * DEEP + "\n"


def test_a_deeply_nested_task_file_is_one_line(tmp_path, capsys) -> None:
    task = _task(tmp_path / "t")
    task.write_text(_deep_toml() + task.read_text())
    code, _, err = _run(["teach", str(task), "--session", str(tmp_path / "s.db")], capsys)
    _one_error(code, err, "nest more than")


def test_a_deeply_nested_experiment_config_is_one_line(tmp_path, capsys) -> None:
    config = tmp_path / "deep.toml"
    config.write_text(_deep_toml("name"))
    code, _, err = _run(["reproduce", "cartpole", "--config", str(config), "--out", str(tmp_path / "o")],
                        capsys)
    _one_error(code, err, "nest more than")
    assert not (tmp_path / "o").exists()


def test_a_deeply_nested_study_file_is_one_line(tmp_path, capsys) -> None:
    study = tmp_path / "study.toml"
    study.write_text(_deep_toml("study"))
    code, _, err = _run(["serve", str(study), "--root", str(tmp_path / "root")], capsys)
    _one_error(code, err, "nest more than")


def test_deeply_nested_keys_and_json_files_are_one_line(tmp_path, capsys) -> None:
    from soaprl.teachers.keys import KeyMap

    keys = tmp_path / "keys.toml"
    keys.write_text(_deep_toml("keys"))
    with pytest.raises(SoaprlError, match="nest more than"):
        KeyMap.from_file(keys)
    deep = tmp_path / "r.json"
    deep.write_text("[" * DEEP + "]" * DEEP)
    code, _, err = _run(["inspect", str(deep)], capsys)
    _one_error(code, err, "nest more than")


def test_the_nesting_limit_is_a_limit_not_the_parsers_recursion() -> None:
    from soaprl.limits import MAX_NESTING, load_json, load_toml

    assert load_json("[" * MAX_NESTING + "]" * MAX_NESTING) is not None
    with pytest.raises(SoaprlError, match="nest more than"):
        load_json("[" * (MAX_NESTING + 1) + "]" * (MAX_NESTING + 1))
    with pytest.raises(SoaprlError, match="nest more than"):
        load_toml("x = " + "[" * (MAX_NESTING + 1) + "]" * (MAX_NESTING + 1))


# --- a task function's output and working directory ----------------------------------------------

def test_a_task_function_printing_leaves_json_stdout_one_object(tmp_path) -> None:
    """As the process (file descriptor 1 is what a print or a worker writes to)."""
    task = _task(tmp_path / "t", "print('chatter from the controller'); return ok(args[0])",
                 controller="ctl:bad")
    proc = subprocess.run([sys.executable, "-m", "soaprl", "teach", str(task), "--max-episodes", "2",
                           "--session", str(tmp_path / "s.db"), "--json"],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["episodes"] == 2  # one object, nothing else
    assert "chatter from the controller" in proc.stderr


def test_a_task_functions_chdir_does_not_move_the_outputs(tmp_path, capsys, monkeypatch) -> None:
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    task = _task(tmp_path / "t", f"os.chdir({str(elsewhere)!r}); return ok(args[0])", controller="ctl:bad")
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(["teach", str(task), "--max-episodes", "2", "--session", "s.db"], capsys)
    assert code == 0, err
    assert (tmp_path / "s.db").is_file() and (tmp_path / "s.reward.json").is_file()
    assert not list(elsewhere.iterdir())


# --- reproduce: a config's task by path from its folder, or by the task file's name ---------------

CONFIG = '''name = "tiny"
task = "{task}"
figure = "t"
title = "tiny"
[teaching]
seeds = [0]
max_episodes = [2]
[rl]
runs = 1
episodes = 2
eval_every = 2
[[curves]]
reward = "soap"
'''


@pytest.mark.parametrize("named", ["../t/task.toml", "tiny-pendulum"])
def test_reproduce_reads_a_configs_task_from_its_folder_or_by_name(tmp_path, capsys, monkeypatch,
                                                                  named: str) -> None:
    task = _task(tmp_path / "t")
    (tmp_path / "configs").mkdir()
    config = tmp_path / "configs" / "tiny.toml"
    config.write_text(CONFIG.format(task=named))
    (tmp_path / "cwd").mkdir()
    monkeypatch.chdir(tmp_path / "cwd")  # not the config's folder
    code, out, err = _run(["reproduce", str(task), "--config", str(config), "--out", str(tmp_path / "o"),
                           "--workers", "1", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)


# --- inputs that are devices; output files named like folders ------------------------------------

@pytest.mark.parametrize("argv", [["inspect", "/dev/zero"], ["learn-reward", "/dev/null", "-o", "r.json"],
                                  ["train", "cartpole", "--reward", "/dev/zero"],
                                  ["train", "cartpole", "--init-policy", "/dev/zero"],
                                  ["reproduce", "cartpole", "--config", "/dev/zero"]])
def test_a_device_input_is_named_as_one(tmp_path, capsys, monkeypatch, argv: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(argv, capsys)
    _one_error(code, err, "character device")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv", [
    ["teach", "cartpole", "--max-episodes", "1", "--session", "new.db/"],
    ["teach", "cartpole", "--max-episodes", "1", "--reward-out", "r.json/"],
    ["learn-reward", "s.db", "--out", "r.json/"],
    ["plot-reward", "r.json", "-o=p.png/"],
    ["train", "cartpole", "--runs", "1", "--episodes", "2", "--out", "res.db/"],
])
def test_an_output_file_name_ending_with_a_slash_is_refused(tmp_path, capsys, monkeypatch,
                                                            argv: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(argv, capsys)
    _one_error(code, err, "names a folder")
    assert not list(tmp_path.iterdir())


# --- numpy's warnings ----------------------------------------------------------------------------

def test_numpy_runtime_warnings_reach_the_user_as_one_line_each(tmp_path, capsys) -> None:
    task = _task(tmp_path / "t", "np.float64(1e308) * np.float64(10.0); return ok(args[0])",
                 controller="ctl:bad")
    code, _, err = _run(["teach", str(task), "--max-episodes", "2", "--session", str(tmp_path / "s.db")],
                        capsys)
    assert code == 0, err
    noise = [ln for ln in err.splitlines() if "RuntimeWarning" in ln or "np.float64" in ln]
    assert noise and all(ln.startswith("warning: overflow") for ln in noise), err


def test_the_warning_format_is_the_hosts_again_after_main(capsys) -> None:
    import warnings

    shown = warnings.showwarning
    with pytest.raises(SystemExit):
        main(["tasks"])
    assert warnings.showwarning is shown
    assert os.getcwd()  # and the working directory is still there


# --- a learned reward on another task's env ------------------------------------------------------

def test_learned_reward_refuses_the_env_of_another_task() -> None:
    """A pendulum reward (2-entry state) on MountainCar (a 2-entry observation too)."""
    import gymnasium as gym
    import numpy as np

    from soaprl.features import RBFSpec
    from soaprl.objectives.reward import LinearReward
    from soaprl.wrappers import LearnedReward

    pendulum = Path(__file__).resolve().parents[1] / "examples" / "pendulum" / "pendulum.toml"
    spec = RBFSpec.from_dict({"kind": "rbf-grid", "dims": [0, 1], "centers": [[-3.0, 3.0], [-8.0, 8.0]],
                              "widths": [3.0, 8.0], "state_size": 2, "normalized": True, "names": []})
    reward = LinearReward(spec=spec, w=np.zeros(spec.n_features), task="pendulum",
                          config={"teach": {"task": str(pendulum)}})
    with pytest.raises(SoaprlError, match="over env Pendulum-v1, the env is MountainCarContinuous-v0"):
        LearnedReward(gym.make("MountainCarContinuous-v0"), reward)
    # Its own env (observed as the task's state, (theta, thetadot)): accepted.
    angle = gym.wrappers.TransformObservation(
        gym.make("Pendulum-v1"), lambda o: np.array([np.arctan2(o[1], o[0]), o[2]]),
        gym.spaces.Box(-np.inf, np.inf, (2,)))
    LearnedReward(angle, reward)
