"""The green light checks the policy alone: `check_alone`'s rollouts, a task's
``green_light_alone``, and scenarios that unset the file's start state."""

from __future__ import annotations

import numpy as np

from soaprl.api import teach
from soaprl.task import get_task
from tests.test_taskfile import BASE, CONTROLLER

EXTRA = '''

def corrected(episode):
    return bool(episode.n_corrections > 0)

def hang(env, state):
    env.unwrapped.state = np.array([float(state[0]), float(state[1])])
    return np.array([np.cos(state[0]), np.sin(state[0]), state[1]], dtype=np.float32)
'''


def _task(tmp_path, extra: str = "", name: str = "task.toml"):  # noqa: ANN001, ANN202
    (tmp_path / "ctl.py").write_text(CONTROLLER + EXTRA)
    text = BASE.replace('success = "ctl:solved"', 'success = "ctl:corrected"')
    head, table = text.split("[policy_features]", 1)  # top-level keys go before the first table
    path = tmp_path / name
    path.write_text(head + extra + "\n[policy_features]" + table)
    return path


def test_a_green_light_given_while_corrected_does_not_count_when_the_task_asks(tmp_path):
    lenient = _task(tmp_path)
    r = teach(str(lenient), teacher="oracle", session=tmp_path / "a.db", max_episodes=4)
    assert r.session.config.get("approved_episode") is not None  # the teacher's green light
    assert r.alone is not None and r.alone.starts == ("start",) and not r.alone.all_solved
    strict = _task(tmp_path, "green_light_alone = true\nalone_seeds = [1, 2]\n", "strict.toml")
    r = teach(str(strict), teacher="oracle", session=tmp_path / "b.db", max_episodes=4)
    # Nobody corrects the rollouts alone, so "corrected" never holds there: teaching goes on.
    assert r.session.config.get("approved_episode") is None and len(r.session.episodes) == 4
    assert r.alone.starts == ("start", "seed 1", "seed 2") and r.alone.to_dict()["n_solved"] == 0
    # The seeds' rollouts start elsewhere than the task's start.
    assert len(set(r.alone.returns)) == 3


def test_a_scenario_can_unset_the_files_start_state(tmp_path):
    extra = ('start_state = [3.14, 0.0]\nstart_hook = "ctl:hang"\n')
    path = _task(tmp_path, extra)
    text = path.read_text() + ("\n[scenarios.own-reset]\nstart_state = false\n"
                               "\n[scenarios.pushed]\nstart_state = [3.14, 1.0]\n")
    path.write_text(text)
    task = get_task(str(path))
    assert task.scenario("nominal").env_options["init_state"] == (3.14, 0.0)
    assert "init_state" not in task.scenario("own-reset").env_options
    assert task.scenario("pushed").env_options["init_state"] == (3.14, 1.0)
    s, _ = task.make_env(**task.scenario("own-reset").env_options).reset()
    hanging = task.make_env(**task.scenario("nominal").env_options).reset()[0]
    np.testing.assert_allclose(hanging[:2], [np.cos(3.14), np.sin(3.14)], rtol=1e-6)
    assert not np.allclose(s[:2], hanging[:2], atol=1e-2)  # the env's own (seeded) reset
