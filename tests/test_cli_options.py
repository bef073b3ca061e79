"""Options checked before any work (issue 12): one line naming the option, nothing written;
``teach --resume`` refuses contradicting options and applies ``--max-episodes``; byte flips in
a session never end in a traceback; stale figures are removed from a reproduce folder."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from soaprl.cli.main import main
from soaprl.cli.outdir import MANIFEST, prune_stale_figures
from soaprl.store.sessions import read_meta, read_session
from soaprl.task import get_task
from soaprl.teachers.base import TeachingStopped, preset
from soaprl.teaching import TeachConfig, teach


def run(argv: list[str], capsys) -> tuple[int, str]:  # noqa: ANN001
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(argv)
    return int(stop.value.code or 0), capsys.readouterr().err


@pytest.mark.parametrize(("args", "words"), [
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--speed", "0"], "--speed must be a positive number"),
    (["--env", "foo=1"], "unknown --env option 'foo' for cartpole; choose from force_mag"),
    (["--env", "max_steps=2.5"], "--env max_steps must be a whole number"),
    (["--init-state", "0,0,5,0"], "ends the episode at the first step"),
])
def test_teach_refuses_bad_options_before_writing(tmp_path, capsys, args, words):
    code, err = run(["teach", "cartpole", "--session", str(tmp_path / "s.db"), *args], capsys)
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert list(tmp_path.iterdir()) == []


def test_visual_servo_env_options_are_listed(tmp_path, capsys):
    code, err = run(["teach", "visual-servo", "--session", str(tmp_path / "s.db"), "--env", "foo=1"],
                    capsys)
    assert code == 2 and "choose from active_joints" in err, err


class _StopAt:
    """A simulated teacher that stops (like Esc) before episode ``stop``."""

    def __init__(self, inner, stop: int) -> None:  # noqa: ANN001
        self.inner, self.stop = inner, stop

    def start_episode(self, index: int, obs: np.ndarray) -> None:
        if index == self.stop:
            raise TeachingStopped(index, during_episode=False)
        self.inner.start_episode(index, obs)

    def __getattr__(self, name: str):  # noqa: ANN204
        return getattr(self.inner, name)


@pytest.fixture
def unfinished(tmp_path) -> Path:
    """A cart-pole session of 2 episodes, stopped before its green light (budget 7)."""
    task = get_task("cartpole")
    env = task.make_env(**task.default_env_options)
    inner = task.make_teacher(preset("noisy", dt=task.dt, max_episodes=7), np.random.default_rng(0), env)
    path = tmp_path / "s.db"
    teach(TeachConfig(task="cartpole", max_episodes=7), path, teacher=_StopAt(inner, 2))
    return path


def test_resume_refuses_contradicting_options_naming_them(unfinished, capsys):
    before = unfinished.read_bytes()
    code, err = run(["teach", "cartpole", "--resume", str(unfinished), "--seed", "3", "--teacher",
                     "oracle", "--env", "masspole=0.2"], capsys)
    assert code == 2 and err.count("\n") == 1, err
    for words in ("--seed 3 (the session has 0)", "--teacher oracle (the session has noisy)",
                  "--env masspole=0.2"):
        assert words in err
    assert unfinished.read_bytes() == before
    code, err = run(["teach", "visual-servo", "--resume", str(unfinished)], capsys)
    assert code == 2 and "is for task 'cartpole', not 'visual-servo'" in err


def test_resume_applies_and_records_max_episodes(unfinished, capsys):
    code, err = run(["teach", "cartpole", "--resume", str(unfinished), "--max-episodes", "4", "--json"],
                    capsys)
    assert code == 0, err
    session = read_session(unfinished)
    assert len(session.episodes) <= 4 and session.episodes[-1].green_light
    meta = read_meta(unfinished)
    assert meta["config"]["max_episodes"] == 4
    assert meta["resumes"] == [{"episodes_done": 2, "changed": {"max_episodes": [7, 4]}}]


@settings(max_examples=30, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(position=st.integers(min_value=0), bit=st.integers(0, 7))
def test_byte_flips_in_a_session_never_end_in_a_traceback(unfinished, capsys, tmp_path_factory,
                                                          position, bit):
    data = bytearray(unfinished.read_bytes())
    data[position % len(data)] ^= 1 << bit
    folder = tmp_path_factory.mktemp("flip")
    path = folder / "s.db"
    path.write_bytes(bytes(data))
    for argv in (["inspect", str(path)], ["inspect", "--verify", str(path)],
                 ["learn-reward", str(path), "--out", str(folder / "r.json"), "--force"]):
        code, err = run(argv, capsys)
        assert code in (0, 2) and "Traceback" not in err
        if code == 2:
            assert err.count("\n") == 1 and err.startswith("error: "), err
    assert path.read_bytes() == bytes(data)


def test_learn_reward_refuses_one_session_twice(unfinished, tmp_path, capsys):
    copy = tmp_path / "copy.db"
    copy.write_bytes(unfinished.read_bytes())
    code, err = run(["learn-reward", str(unfinished), str(copy), "--out", str(tmp_path / "r.json")],
                    capsys)
    assert code == 2 and "given twice" in err, err
    assert not (tmp_path / "r.json").exists()


def test_plot_reward_prints_the_path_it_wrote(unfinished, tmp_path, capsys):
    reward = tmp_path / "r.json"
    assert run(["learn-reward", str(unfinished), "--out", str(reward)], capsys)[0] == 0
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["plot-reward", str(reward), "--out", str(tmp_path / "p4b"), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["out"] == str(tmp_path / "p4b.png") and (tmp_path / "p4b.png").is_file()


def test_stale_figures_are_removed_only_if_reproduce_wrote_them(tmp_path):
    for name in ("fig2.png", "fig2.svg", "fig3a.png", "fig3a.svg", "mine.png"):
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "report.md").write_text("![Fig. 2](fig2.png)\n![Fig. 3a](fig3a.png)\n")
    assert prune_stale_figures(tmp_path) == []  # the first run records what it wrote
    assert json.loads((tmp_path / MANIFEST).read_text()) == ["fig2.png", "fig2.svg", "fig3a.png",
                                                             "fig3a.svg"]
    (tmp_path / "report.md").write_text("![Fig. 2](fig2.png)\n")  # reproduce --figure 2
    assert prune_stale_figures(tmp_path) == ["fig3a.png", "fig3a.svg"]
    assert sorted(p.name for p in tmp_path.glob("*.png")) == ["fig2.png", "mine.png"]


def test_help_and_session_dir(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    code, err = run(["teach", "cartpole", "--session", str(tmp_path / "d")], capsys)
    assert code == 2 and "is a directory; give the session file a file name" in err


def test_reward_row_flip_is_reported_by_episode(unfinished, tmp_path):
    path = tmp_path / "flip.db"
    path.write_bytes(unfinished.read_bytes())
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE episodes SET baseline_return = baseline_return + 1 WHERE idx = 1")
    conn.close()
    from soaprl.errors import SoaprlError

    with pytest.raises(SoaprlError, match="episode 1 is corrupt"):
        read_session(path)
