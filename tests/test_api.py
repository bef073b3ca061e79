"""The public API: what ``import soaprl`` exposes, and teach / learn_reward / train end to end."""

from __future__ import annotations

import inspect
import subprocess
import sys

import numpy as np
import pytest

import soaprl
from soaprl.errors import SoaprlError

INIT = [(0.0, 0.0, 0.0, 0.01), (0.0, 0.0, 0.0, -0.6)]


def test_every_public_name_resolves_and_has_a_docstring():
    for name in soaprl.__all__:
        value = getattr(soaprl, name)
        if name == "__version__":
            assert value == soaprl._version.__version__
            continue
        assert inspect.getdoc(value), f"soaprl.{name} has no docstring"
    assert set(soaprl.__all__) - {"__version__"} == set(soaprl._LOCATIONS)
    with pytest.raises(AttributeError):
        soaprl.not_a_name  # noqa: B018


def test_import_is_lazy_and_help_lists_the_api():
    code = ("import sys, soaprl; heavy = [m for m in ('soaprl.api', 'soaprl.teaching', 'numba') "
            "if m in sys.modules]; print('heavy', heavy); help(soaprl)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={"PAGER": "cat", "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert "heavy []" in proc.stdout  # the CLI does not pay for the library's imports
    # Signatures and class headers, which only the generated sections hold (not the docstring).
    for entry in ("teach(task", "learn_reward(sessions", "train(task", "read_session(path",
                  "register_task(name", "get_task(task", "task_names()", "gym_task(",
                  "class LinearReward", "class LearnedReward(", "class LearnedRewardVecEnv(",
                  "class Task(", "class TrainResult("):
        assert entry in proc.stdout, entry


def test_teach_learn_train_round_trip(tmp_path):
    first = soaprl.teach("cartpole", seed=0, session=tmp_path / "run1.db", max_episodes=40,
                         env_options={"init_state": INIT[0]})
    second = soaprl.teach("cartpole", seed=0, session=tmp_path / "run2.db", max_episodes=60,
                          env_options={"init_state": INIT[1]}, init_reward=first.reward)
    assert first.solved and second.solved
    # The second run started from the first's SOAP weights.
    assert np.array_equal(second.session.w_init, first.reward.w)
    assert soaprl.read_session(tmp_path / "run2.db").content_hash == second.session.content_hash
    # Sessions as files or as objects give the same reward.
    from_files = soaprl.learn_reward([tmp_path / "run1.db", tmp_path / "run2.db"], method="perceptron")
    from_objects = soaprl.learn_reward([first, second.session], method="perceptron")
    assert np.allclose(from_files.w, from_objects.w) and from_files.task == "cartpole"
    reward_file = second.reward.save(tmp_path / "soap.json")
    result = soaprl.train("cartpole", reward=reward_file, scenario="nominal", runs=2, episodes=20,
                          eval_every=10, init_policy=second, out=tmp_path / "results.db")
    assert len(result.runs) == 2 and result.skipped == 0
    assert result.config.reward_name == "soap" and result.config.init_theta is not None
    assert list(result.runs[0].eval_episodes) == [0, 10, 20]
    # The taught policy balances from its own start: the first evaluation is at the cap.
    assert result.runs[0].eval_steps[0] == 5000
    again = soaprl.train("cartpole", reward=second.reward, scenario="nominal", runs=2, episodes=20,
                         eval_every=10, init_policy=tmp_path / "run2.db", out=tmp_path / "results.db")
    assert again.skipped == 2  # same config: read back, not recomputed
    assert np.array_equal(again.final_env_returns(), result.final_env_returns())


def test_bad_input_is_one_line_and_writes_nothing(tmp_path):
    with pytest.raises(SoaprlError, match="unknown task"):
        soaprl.teach("no-such-task", session=tmp_path / "x.db")
    with pytest.raises(SoaprlError, match="bad env option"):
        soaprl.teach("cartpole", session=tmp_path / "x.db", env_options={"no_such": 1})
    assert not (tmp_path / "x.db").exists()
    with pytest.raises(SoaprlError, match="resume=True needs"):
        soaprl.teach("cartpole", resume=True)
    with pytest.raises(SoaprlError, match="unknown engine"):
        soaprl.train("cartpole", engine="sb3-dqn", episodes=2, out=tmp_path / "r.db")
    with pytest.raises(SoaprlError, match="unknown method"):
        soaprl.learn_reward([tmp_path / "x.db"], method="magic")
    with pytest.raises(SoaprlError, match="no such session"):
        soaprl.learn_reward(tmp_path / "missing.db")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_reward_of_another_task_is_refused(tmp_path):
    vs = soaprl.get_task("visual-servo")
    alien = soaprl.LinearReward(spec=vs.reward_features(), w=np.zeros(vs.reward_features().n_features),
                                task="visual-servo")
    with pytest.raises(SoaprlError, match="not 'cartpole'"):
        soaprl.train("cartpole", reward=alien, episodes=2, out=tmp_path / "r.db")
    with pytest.raises(SoaprlError, match="not 'cartpole'"):
        soaprl.teach("cartpole", init_reward=alien, session=tmp_path / "t.db")
    assert not any(tmp_path.iterdir())


def test_a_task_built_in_python_is_registered_for_its_configs(tmp_path):
    base = soaprl.get_task("cartpole")
    from dataclasses import replace

    mine = replace(base, name="api-test-cartpole")
    result = soaprl.teach(mine, seed=0, session=tmp_path / "mine.db", max_episodes=2)
    assert result.session.task == "api-test-cartpole"
    assert soaprl.get_task("api-test-cartpole") is mine
    with pytest.raises(SoaprlError, match="another task is registered"):
        soaprl.teach(replace(base, name="api-test-cartpole"), session=tmp_path / "other.db")
