"""Task files: what they declare, bad input (one line, exit 2, nothing written), task identity.

A task file over Pendulum-v1 is written into a scratch folder with its own controller module
(resolved against the file's folder); each bad variant must fail to load with a one-line
``SoaprlError`` naming the file and the key, and ``soaprl teach FILE`` must exit 2 without
writing anything. Sessions and rewards record the file's hash: another task, or the same
task file edited since, is refused.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from soaprl.cli.main import main as cli_main
from soaprl.errors import SoaprlError
from soaprl.gym_task import gym_task
from soaprl.objectives.reward import LinearReward
from soaprl.rl.gym_rollout import GymRollout
from soaprl.task import Task, get_task, register_task
from soaprl.taskfile import load_task_file
from soaprl.teaching import TeachConfig, teach
from tests.conftest import assert_one_line_error, run_cli

REPO = Path(__file__).resolve().parents[1]
PENDULUM = REPO / "examples" / "pendulum"
MOUNTAIN_CAR = REPO / "examples" / "mountain_car" / "mountain_car.toml"

CONTROLLER = '''
import numpy as np

def ok(state):
    return np.array([-2.0 * state[2]])

def wrong_shape(state):
    return np.zeros(3)

def nan(state):
    return np.array([float("nan")])

def solved(episode):
    return episode.baseline_return > -100.0
'''

BASE = '''name = "tiny-pendulum"
env = "Pendulum-v1"
controller = "ctl:ok"
success = "ctl:solved"
max_steps = 30

[policy_features]
dims = [0, 1, 2]
lows = [-1.0, -1.0, -8.0]
highs = [1.0, 1.0, 8.0]
counts = [3, 3, 5]
'''


def _write(folder: Path, text: str, name: str = "task.toml") -> Path:
    (folder / "ctl.py").write_text(CONTROLLER)
    path = folder / name
    path.write_text(text)
    return path


def _one_line(exc: pytest.ExceptionInfo, *words: str) -> str:
    msg = str(exc.value)
    assert msg and "\n" not in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:  # noqa: ANN001
    """Run the CLI in this process (the code path of the ``soaprl`` command)."""
    with pytest.raises(SystemExit) as done:
        cli_main(argv)
    out = capsys.readouterr()
    return int(done.value.code or 0), out.out, out.err


# --- a good file ----------------------------------------------------------------------------------


def test_a_minimal_file_gives_a_task_with_the_envs_defaults(tmp_path):
    task = load_task_file(_write(tmp_path, BASE))
    assert isinstance(task, Task) and task.name == "tiny-pendulum"
    assert task.dt == 0.05 and task.max_steps == 30 and task.action_dim == 1
    assert task.policy_features().n_features == 45 and task.reward_features().n_features == 45
    assert task.source == str((tmp_path / "task.toml").resolve()) and len(task.source_hash) == 64
    assert list(task.scenarios) == ["nominal"] and task.make_rollout is None
    # Actions: the policy's [-1, 1] is the env's [-2, 2] N m; the controller is normalized too.
    env = task.make_env()
    assert env.action_space.low[0] == -1.0 and env.action_space.high[0] == 1.0
    teacher = task.make_teacher(__import__("soaprl.teachers.base", fromlist=["x"]).preset("oracle"),
                                np.random.default_rng(0), env)
    np.testing.assert_allclose(teacher.controller(np.array([1.0, 0.0, 0.5])), [-0.5])
    # get_task routes paths to the loader and caches per content.
    assert get_task(str(tmp_path / "task.toml")) is task


def test_same_module_name_in_two_task_folders_stays_apart(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    ta = load_task_file(_write(a, BASE))
    (b / "ctl.py").write_text(CONTROLLER.replace("-2.0 * state[2]", "+2.0 * state[2]"))
    (b / "task.toml").write_text(BASE)
    tb = load_task_file(b / "task.toml")
    env = ta.make_env()
    rng = np.random.default_rng(0)
    from soaprl.teachers.base import preset

    s = np.array([1.0, 0.0, 0.5])
    assert ta.make_teacher(preset("oracle"), rng, env).controller(s)[0] == pytest.approx(-0.5)
    assert tb.make_teacher(preset("oracle"), rng, env).controller(s)[0] == pytest.approx(0.5)


def test_a_task_in_python_without_a_file_is_the_same_thing():
    def controller(state):  # noqa: ANN001, ANN202
        return np.array([-2.0 * state[2]])

    task = gym_task("py-pendulum", "Pendulum-v1", controller=controller, max_steps=30,
                    policy_features={"dims": [0, 1, 2], "lows": [-1, -1, -8], "highs": [1, 1, 8],
                                     "counts": [3, 3, 5]},
                    success_return=-100.0)
    register_task("py-pendulum", lambda: task, replace=True)
    assert get_task("py-pendulum") is task and task.source == "python" and task.source_hash is None
    out = GymRollout("py-pendulum").run(np.zeros(45))
    assert out.steps == 30 and out.ret == out.env_return < 0


# --- bad files: one line naming the file and the key; the CLI exits 2 and writes nothing -----------

BAD = {
    "missing-key": (BASE.replace('controller = "ctl:ok"\n', ""), ["missing key 'controller'"]),
    "unknown-key": (BASE.replace("max_steps = 30", "max_steps = 30\ncolour = 'red'"),
                    ["unknown key 'colour'"]),
    "unknown-feature-key": (BASE + "spacing = 2\n", ["policy_features", "unknown key 'spacing'"]),
    "wrong-type": (BASE.replace("max_steps = 30", 'max_steps = "30"'), ["max_steps", "integer"]),
    "not-toml": (BASE + "[[[", ["not valid TOML"]),
    "unknown-gym-id": (BASE.replace("Pendulum-v1", "NoSuchEnv-v9"), ["env", "unknown gymnasium id"]),
    "controller-import": (BASE.replace("ctl:ok", "no_such_module:ok"), ["controller", "cannot be imported"]),
    "controller-attribute": (BASE.replace("ctl:ok", "ctl:missing"), ["controller", "no attribute"]),
    "controller-shape": (BASE.replace("ctl:ok", "ctl:wrong_shape"), ["controller", "shape"]),
    "controller-nan": (BASE.replace("ctl:ok", "ctl:nan"), ["controller", "non-finite"]),
    "inverted-bounds": (BASE.replace("highs = [1.0, 1.0, 8.0]", "highs = [1.0, -2.0, 8.0]"),
                        ["policy_features", "inverted"]),
    "discrete-actions": (BASE.replace("Pendulum-v1", "CartPole-v1").replace("max_steps = 30", ""),
                         ["COACH needs a continuous Box action space"]),
    "start-without-hook": (BASE.replace("max_steps = 30", "max_steps = 30\nstart_state = [3.1, 0.0]"),
                           ["start_state", "start_hook"]),
    "registered-name": (BASE.replace('"tiny-pendulum"', '"cartpole"'), ["name", "registered"]),
    "no-green-light": (BASE.replace('success = "ctl:solved"\n', ""), ["success"]),
    "coach-unknown-key": (BASE + "[coach]\nrate = 1.0\n", ["coach", "unknown key 'rate'"]),
    "coach-bad-rule": (BASE + "[coach]\nstep_rule = 'big'\n", ["coach", "step_rule"]),
    "coach-bad-e": (BASE + "[coach]\nerror_magnitude = -1.0\n", ["coach", "error_magnitude"]),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_task_file_is_one_line_naming_file_and_key(tmp_path, case):
    text, words = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(SoaprlError) as exc:
        load_task_file(path)
    msg = _one_line(exc, *words)
    assert msg.startswith(f"task file {path}:")


@pytest.mark.parametrize("case", list(BAD))
def test_teach_on_a_bad_task_file_exits_2_and_writes_nothing(tmp_path, monkeypatch, capsys, case):
    text, words = BAD[case]
    path = _write(tmp_path, text)
    monkeypatch.chdir(tmp_path)
    code, out, err = _cli(["teach", str(path), "--teacher", "noisy", "--seed", "3"], capsys)
    assert code == 2 and out == ""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: task file"), err
    assert all(w in lines[0] for w in words)
    assert not (tmp_path / "runs").exists()


def test_the_soaprl_command_refuses_a_discrete_env(tmp_path):
    path = _write(tmp_path, BAD["discrete-actions"][0])
    proc = run_cli("teach", str(path), "--teacher", "noisy", "--seed", "3", cwd=tmp_path)
    assert_one_line_error(proc)
    assert proc.returncode == 2 and "COACH needs a continuous Box action space" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ctl.py", "task.toml"]


# --- identity: sessions and rewards of another task or of an edited task file --------------------


@pytest.fixture()
def pendulum_copy(tmp_path):
    """A copy of the pendulum example, with a short session and its SOAP reward."""
    folder = tmp_path / "pendulum"
    shutil.copytree(PENDULUM, folder, ignore=shutil.ignore_patterns("__pycache__"))
    task_file = folder / "pendulum.toml"
    result = teach(TeachConfig(task=str(task_file), teacher="noisy", seed=0, max_episodes=2,
                               env_options={"max_steps": 30}), tmp_path / "s.db")
    result.reward.save(tmp_path / "soap.json")
    return task_file, tmp_path / "s.db", tmp_path / "soap.json"


def test_sessions_and_rewards_record_the_task_file(pendulum_copy, capsys):
    task_file, session, reward_file = pendulum_copy
    task = get_task(task_file)
    reward = LinearReward.load(reward_file)
    assert reward.task == "pendulum" and reward.task_hash == task.source_hash
    code, out, _ = _cli(["inspect", str(session), "--json"], capsys)
    assert code == 0
    summary = __import__("json").loads(out)
    assert summary["task_file"] == str(task_file.resolve()) and summary["task_check"] == "ok"
    assert summary["task_hash"] == task.source_hash
    out_file = task_file.parent.parent / "perceptron.json"
    # A task file is code: a command (a fresh process) never runs the path recorded in the
    # session, only one named on its command line.
    proc = run_cli("learn-reward", str(session), "-m", "perceptron", "-o", str(out_file))
    assert_one_line_error(proc)
    assert proc.returncode == 2 and "--task" in proc.stderr and "is code" in proc.stderr
    assert not out_file.exists()
    code, out, err = _cli(["learn-reward", str(session), "-m", "perceptron", "-o", str(out_file), "--json",
                           "--task", str(task_file)], capsys)
    assert code == 0, err
    learned = LinearReward.load(out_file)
    assert learned.task_hash == task.source_hash and learned.method == "perceptron"
    assert __import__("json").loads(out)["epic_to_baseline"] is not None


def test_an_edited_task_file_refuses_its_old_sessions_and_rewards(pendulum_copy, capsys):
    task_file, session, reward_file = pendulum_copy
    task_file.write_text(task_file.read_text() + "\n# edited\n")
    edited = get_task(task_file)
    out_file = task_file.parent.parent / "again.json"
    code, _, err = _cli(["learn-reward", str(session), "-o", str(out_file)], capsys)
    assert code == 2 and "another version of the task file" in err and not out_file.exists()
    code, _, err = _cli(["teach", str(task_file), "--resume", str(session)], capsys)
    assert code == 2 and "another version" in err
    code, _, err = _cli(["teach", str(task_file), "--init-reward", str(reward_file),
                         "--session", str(task_file.parent / "n.db")], capsys)
    assert code == 2 and "another version" in err and not (task_file.parent / "n.db").exists()
    with pytest.raises(SoaprlError, match="another version"):
        GymRollout(edited, reward=LinearReward.load(reward_file))
    code, _, err = _cli(["inspect", str(session), "--task", str(task_file)], capsys)
    assert code == 2 and "another version" in err
    # A session of the edited file learns; mixed with the old one it is refused.
    fresh = task_file.parent / "fresh.db"
    teach(TeachConfig(task=str(task_file), teacher="noisy", seed=1, max_episodes=2,
                      env_options={"max_steps": 30}), fresh)
    code, _, err = _cli(["learn-reward", str(fresh), str(session), "-o", str(out_file), "--task",
                         str(task_file)], capsys)
    assert code == 2 and "different versions of the task file" in err and not out_file.exists()
    code, _, err = _cli(["learn-reward", str(fresh), "-o", str(out_file), "--task", str(task_file)], capsys)
    assert code == 0 and LinearReward.load(out_file).task_hash == edited.source_hash


def test_a_session_or_reward_of_another_task_is_refused(pendulum_copy, capsys):
    task_file, session, reward_file = pendulum_copy
    out_file = task_file.parent.parent / "x.json"
    code, _, err = _cli(["learn-reward", str(session), "--task", str(MOUNTAIN_CAR), "-o", str(out_file)],
                        capsys)
    assert code == 2 and "is for task 'pendulum', not 'mountain-car'" in err and not out_file.exists()
    code, _, err = _cli(["teach", str(MOUNTAIN_CAR), "--init-reward", str(reward_file),
                         "--session", str(task_file.parent / "m.db")], capsys)
    assert code == 2 and "not 'mountain-car'" in err and not (task_file.parent / "m.db").exists()
    with pytest.raises(SoaprlError, match="not 'mountain-car'"):
        GymRollout(MOUNTAIN_CAR, reward=LinearReward.load(reward_file))
    code, _, err = _cli(["plot-reward", str(reward_file), "--task", "cartpole", "-o",
                         str(task_file.parent / "p.png")], capsys)
    assert code == 2 and "not 'cartpole'" in err


def test_a_moved_task_file_is_found_with_task(pendulum_copy, capsys):
    task_file, session, _ = pendulum_copy
    moved = task_file.parent.parent / "moved"
    shutil.move(task_file.parent, moved)
    out_file = moved.parent / "soap2.json"
    code, _, err = _cli(["learn-reward", str(session), "-o", str(out_file)], capsys)
    assert code == 2 and "--task" in err and "gone" in err
    code, _, err = _cli(["learn-reward", str(session), "-o", str(out_file), "--task",
                         str(moved / "pendulum.toml")], capsys)
    assert code == 0, err
    assert LinearReward.load(out_file).task_hash == get_task(moved / "pendulum.toml").source_hash
