"""Every user function of a task file x every way it can misbehave: one ``error:`` line.

A task file names code (``module:function``) that soaprl calls: the env factory, the
controller, ``state``, ``start_hook``, ``success``, ``failure``, ``preference`` and the
reference reward. Each may raise, answer with the wrong shape or the wrong type, answer NaN,
or call ``sys.exit`` (which must not end the command with success), or raise a BaseException that is
not an Exception (GeneratorExit). For every cell of that
table the command exits 2 with exactly one line naming the function's key, and leaves no file
but what it had recorded before (a new session that recorded no episode is removed).

Also here: the size limits (every size a user gives x "huge") and the bounded read of a task
file that is a device.
"""

from __future__ import annotations

import contextlib
import gc
from pathlib import Path

import pytest

from soaprl.cli.main import main
from soaprl.store.sessions import read_session

FUNCTIONS = ("env", "controller", "state", "start_hook", "success", "failure", "preference",
             "reference_reward")
BEHAVIOURS = ("raises", "wrong-shape", "wrong-type", "nan", "exits", "base-exception")

#: What the bad function does, by behaviour; ``{ok}`` is the good answer's expression.
_BODIES = {
    "raises": "raise RuntimeError('boom')",
    "exits": "raise SystemExit(0)",
    "base-exception": "raise GeneratorExit('not an Exception')",
}

#: The misbehaving answers per function (wrong shape, wrong type, NaN).
_ANSWERS = {
    "controller": {"wrong-shape": "np.zeros(3)", "wrong-type": "'left'", "nan": "np.array([np.nan])"},
    # state: right at the first call (it sets the state size), then wrong.
    "state": {"wrong-shape": "np.zeros(3 if _n() == 1 else 5)", "wrong-type": "'state'",
              "nan": "np.array([np.nan, 0.0, 0.0])"},
    "start_hook": {"wrong-shape": "np.zeros(7)", "wrong-type": "'obs'",
                   "nan": "np.array([np.nan, 0.0, 0.0])"},
    "success": {"wrong-shape": "[True, False]", "wrong-type": "'yes'", "nan": "float('nan')"},
    "failure": {"wrong-shape": "[True, False]", "wrong-type": "'yes'", "nan": "float('nan')"},
    "preference": {"wrong-shape": "[1.0, 2.0]", "wrong-type": "'better'", "nan": "float('nan')"},
    "reference_reward": {"wrong-shape": "np.zeros(len(states) + 1)", "wrong-type": "'r'",
                         "nan": "np.full(len(states), np.nan)"},
    "env": {"wrong-shape": "gym.make('Pendulum-v1', max_episode_steps=30).unwrapped and _Matrix()",
            "wrong-type": "'Pendulum-v1'", "nan": "_NaNObs(gym.make('Pendulum-v1'))"},
}
_SIGNATURES = {"controller": "state", "state": "env, obs", "start_hook": "env, start",
               "success": "episode", "failure": "episode", "preference": "episode",
               "reference_reward": "states", "env": "**kwargs"}

MODULE = '''
import gymnasium as gym
import numpy as np

_calls = [0]


def _n():
    _calls[0] += 1
    return _calls[0]


class _Matrix(gym.Env):
    """An env whose actions are a matrix, not a vector."""
    action_space = gym.spaces.Box(-1.0, 1.0, (2, 2))
    observation_space = gym.spaces.Box(-1.0, 1.0, (3,))


class _NaNObs(gym.ObservationWrapper):
    def observation(self, obs):
        return np.full(3, np.nan)


def ok(state):
    return np.array([-2.0 * state[2]])


def hook(env, start):
    return env.unwrapped._get_obs()


def solved(episode):
    return False


def bad({signature}):
    {body}
'''

BASE = '''name = "tiny-pendulum"
env = "{env}"
controller = "{controller}"
success = "{success}"
max_steps = 30
{extra}
[policy_features]
dims = [0, 1, 2]
lows = [-1.0, -1.0, -8.0]
highs = [1.0, 1.0, 8.0]
counts = [3, 3, 3]
{tables}'''

REFERENCE = '''
[reference_reward]
function = "ctl:bad"
lows = [-1.0, -1.0, -8.0]
highs = [1.0, 1.0, 8.0]
'''


def _task_file(folder: Path, function: str, behaviour: str) -> Path:
    body = _BODIES.get(behaviour) or f"return {_ANSWERS[function][behaviour]}"
    (folder / "ctl.py").write_text(MODULE.format(signature=_SIGNATURES[function], body=body))
    keys = {"env": "Pendulum-v1", "controller": "ctl:ok", "success": "ctl:solved"}
    extra = []
    if function in ("env", "controller", "success"):
        keys[function] = "ctl:bad"
    elif function in ("state", "failure", "preference"):
        extra.append(f'{function} = "ctl:bad"')
    elif function == "start_hook":
        extra.append('start_hook = "ctl:bad"\nstart_state = [3.14, 0.0]')
    text = BASE.format(**keys, extra="\n".join(extra),
                       tables=REFERENCE if function == "reference_reward" else "")
    path = folder / "task.toml"
    path.write_text(text)
    return path


def _command(function: str, task: Path, folder: Path) -> list[str]:
    if function == "failure":  # only RL rollouts ask whether an episode failed
        return ["train", str(task), "--runs", "1", "--episodes", "2", "--workers", "1",
                "--out", str(folder / "results.db")]
    return ["teach", str(task), "--max-episodes", "3", "--session", str(folder / "s.db")]


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return int(stop.value.code or 0), capsys.readouterr().err


CELLS = [(f, b) for f in FUNCTIONS for b in BEHAVIOURS]


@pytest.mark.parametrize(("function", "behaviour"), CELLS, ids=[f"{f}|{b}" for f, b in CELLS])
def test_a_misbehaving_task_function_is_one_error_line(tmp_path, capsys, monkeypatch, function: str,
                                                      behaviour: str) -> None:
    monkeypatch.chdir(tmp_path)
    folder = tmp_path / f"{function}-{behaviour}"
    folder.mkdir()
    task = _task_file(folder, function, behaviour)
    code, err = _run(_command(function, task, folder), capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    # Progress lines of the episodes or runs before it may come first; one error line ends it.
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1 and lines[-1] == errors[0] and "Traceback" not in err, err
    assert function in errors[0], err
    gc.collect()  # a connection an in-process traceback kept alive closes (a process exits)
    left = sorted(p.name for p in folder.iterdir() if p.name not in ("ctl.py", "task.toml", "__pycache__"))
    if "s.db" in left:  # episodes finished before the function failed are kept, and read back
        kept = read_session(folder / "s.db")  # (one whose question failed: awaiting its answer)
        assert kept.episodes or kept.pending is not None
        left.remove("s.db")
    if "results.db" in left:
        # In this process a pool worker may still hold the store for a moment after the error
        # (the command's own process exits and SQLite removes these; test_process_lifetime).
        left = [n for n in left if n not in ("results.db", "results.db-wal", "results.db-shm")]
    assert not left, f"files left beside: {left}"


# --- sizes x huge ------------------------------------------------------------------------------

HUGE_TASK = {
    "counts": ("counts = [3, 3, 3]", "counts = [200, 200, 200]", "features"),
    "max_steps": ("max_steps = 30", "max_steps = 1000000000000", "max_steps"),
}


@pytest.mark.parametrize("size", sorted(HUGE_TASK))
def test_a_huge_size_in_a_task_file_is_refused_before_allocation(tmp_path, capsys, size: str) -> None:
    folder = tmp_path / "t"
    folder.mkdir()
    task = _task_file(folder, "success", "raises")  # success runs only once teaching has begun
    good, huge, says = HUGE_TASK[size]
    task.write_text(task.read_text().replace(good, huge))
    code, err = _run(["teach", str(task), "--session", str(folder / "s.db")], capsys)
    assert code == 2 and err.startswith("error: ") and says in err and "more than soaprl allows" in err
    assert not (folder / "s.db").exists()


HUGE_CLI = {
    "train --runs": ["train", "cartpole", "--runs", str(10**12), "--episodes", "2"],
    "train --episodes": ["train", "cartpole", "--runs", "1", "--episodes", str(10**12)],
    "teach --max-episodes": ["teach", "cartpole", "--max-episodes", str(10**12)],
    "teach --env max_steps": ["teach", "mountain-car-example", "--env", f"max_steps={10**12}"],
}


@pytest.mark.parametrize("size", sorted(HUGE_CLI))
def test_a_huge_size_on_the_command_line_is_refused(tmp_path, capsys, monkeypatch, size: str) -> None:
    monkeypatch.chdir(tmp_path)
    argv = list(HUGE_CLI[size])
    if argv[1] == "mountain-car-example":
        argv[1] = str(Path(__file__).resolve().parents[1] / "examples" / "mountain_car" / "mountain_car.toml")
    code, err = _run([*argv, "--out" if argv[0] == "train" else "--session",
                      str(tmp_path / ("r.db" if argv[0] == "train" else "s.db"))], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "more than soaprl allows" in lines[0], err
    assert not any(tmp_path.iterdir())


def test_a_huge_run_count_in_a_config_is_refused(tmp_path, capsys) -> None:
    from soaprl.experiments.config import builtin_config_names
    from soaprl.task import get_task

    name = next(n for n in builtin_config_names("cartpole") if n.endswith("-quick"))
    text = (get_task("cartpole").configs / f"{name}.toml").read_text()
    import re

    config = tmp_path / "c.toml"
    config.write_text(re.sub(r"(?m)^runs\s*=\s*\d+", f"runs = {10**12}", text))
    code, err = _run(["reproduce", "cartpole", "--config", str(config), "--out", str(tmp_path / "o")],
                     capsys)
    assert code == 2 and "more than soaprl allows" in err, err
    assert not (tmp_path / "o").exists()


def test_a_device_as_a_task_file_is_not_read(capsys) -> None:
    # /dev/zero would never end: a task file is read only if it is a regular file, and bounded.
    code, err = _run(["teach", "/dev/zero"], capsys)
    assert code == 2 and "device or special file" in err, err


def test_a_controller_that_exits_does_not_end_the_command_with_success(tmp_path, capsys) -> None:
    task = _task_file(tmp_path, "controller", "exits")
    with contextlib.suppress(SystemExit):
        code, err = _run(["teach", str(task), "--session", str(tmp_path / "s.db")], capsys)
    assert code == 2 and "controller: raised SystemExit" in err


def test_nan_mid_episode_leaves_no_session_that_blocks_the_next(tmp_path, capsys):
    # The state turns NaN in the middle of the first episode: no 0-episode session is left to
    # refuse the same --session next time.
    task = _task_file(tmp_path, "state", "raises")
    (tmp_path / "ctl.py").write_text(MODULE.format(
        signature="env, obs", body="return np.full(3, np.nan) if _n() > 10 else np.asarray(obs)"))
    code, err = _run(["teach", str(task), "--session", str(tmp_path / "s.db")], capsys)
    assert code == 2 and "not finite" in err, err
    assert not list(tmp_path.glob("s.db*")) and not list(tmp_path.glob(".s.db*"))


@pytest.mark.parametrize("behaviour", ["raises", "wrong-type", "exits"])
def test_a_state_function_failing_in_rl_rollouts_is_one_error_line(tmp_path, capsys, behaviour):
    # The RL rollouts call ``state`` on their own path: right at load, wrong from then on.
    task = _task_file(tmp_path, "state", behaviour)
    wrong = {"raises": "raise RuntimeError('boom')", "wrong-type": "return 'state'",
             "exits": "raise SystemExit(0)"}[behaviour]
    (tmp_path / "ctl.py").write_text(MODULE.format(
        signature="env, obs", body=f"if _n() > 3:\n        {wrong}\n    return np.asarray(obs)"))
    code, err = _run(["train", str(task), "--runs", "1", "--episodes", "2", "--workers", "1", "--out",
                      str(tmp_path / "r.db")], capsys)
    errors = [ln for ln in err.splitlines() if ln.startswith("error: ")]
    assert code == 2 and len(errors) == 1 and "state" in errors[0] and "Traceback" not in err, err
