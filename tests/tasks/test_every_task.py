"""Every registered task and both example task files, through the whole pipeline, small.

As gymnasium's tests run every registered env through the API checks, these run every task
(built-in, installed through the ``soaprl.tasks`` entry points, and the examples' task files):
the env checker, a few taught episodes with the simulated teacher, each reward learner, a few
RL episodes through the one training loop, and the keyboard window under SDL's dummy driver.
Episodes are capped short so the whole file stays fast.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pygame
import pytest
from gymnasium.utils.env_checker import check_env

from soaprl.objectives.learners import get_learner, learner_names
from soaprl.rl.training import TrainConfig, make_rollout, run_training
from soaprl.task import get_task, task_names
from soaprl.teachers.base import preset
from soaprl.teachers.keyboard import KeyboardTeacher, ScriptedKeys
from soaprl.teaching import TeachConfig, teach

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = [str(REPO / "examples" / "pendulum" / "pendulum.toml"),
            str(REPO / "examples" / "mountain_car" / "mountain_car.toml")]
TASKS = [*task_names(), *EXAMPLES]
SHORT = 40  # steps per episode in these tests


def _id(task: str) -> str:
    return Path(task).stem if task.endswith(".toml") else task


class ThreeEpisodes:
    """The task's simulated teacher, giving the green light after exactly three episodes (on
    these short episodes some tasks look solved at once, and a reward needs two episodes)."""

    def __init__(self, inner) -> None:  # noqa: ANN001
        self.inner = inner

    def start_episode(self, index, initial_state):  # noqa: ANN001, ANN201
        return self.inner.start_episode(index, initial_state)

    def correction(self, state, action):  # noqa: ANN001, ANN201
        return self.inner.correction(state, action)

    def preference(self, episode, previous):  # noqa: ANN001, ANN201
        return self.inner.preference(episode, previous)

    def green_light(self, episodes) -> bool:  # noqa: ANN001
        return len(episodes) >= 3


@pytest.fixture(scope="module", params=TASKS, ids=_id)
def taught(request, tmp_path_factory):
    """(task reference, task, a three-episode session taught by the noisy simulated teacher)."""
    task = get_task(request.param)
    options = {**task.default_env_options, "max_steps": SHORT}
    inner = task.make_teacher(preset("noisy", dt=task.dt), np.random.default_rng(1),
                              task.make_env(**options))
    path = tmp_path_factory.mktemp(_id(request.param)) / "s.db"
    result = teach(TeachConfig(task=request.param, teacher="noisy", seed=1, max_episodes=3,
                               env_options={"max_steps": SHORT}), path, teacher=ThreeEpisodes(inner))
    return request.param, task, result


@pytest.mark.parametrize("ref", TASKS, ids=_id)
def test_env_passes_the_gymnasium_checker(ref):
    task = get_task(ref)
    env = task.make_env(**task.default_env_options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # soaprl wrappers: the checker warns that it is one
        # The close check remakes the env from env.spec, which cannot rebuild a task's wrapper;
        # closing twice is checked below instead.
        check_env(env, skip_render_check=True, skip_close_check=True)
    obs, _ = env.reset()
    assert obs.shape == (task.policy_features().state_size,)
    assert env.action_space.shape == (task.action_dim,)
    env.close()
    env.close()


def test_teaching_records_a_session(taught):
    ref, task, result = taught
    eps = result.session.episodes
    assert len(eps) == 3
    assert all(0 < ep.length <= SHORT for ep in eps)
    assert sum(ep.n_corrections for ep in eps) > 0, "the simulated teacher never corrected"
    assert all(ep.preference in (-1, 0, 1) for ep in eps[1:])
    assert result.session.task == task.name
    assert result.session.config.get("task_hash") == task.source_hash
    # The taught policy moved away from zero and acts within [-1, 1].
    assert np.any(result.policy.theta != 0)
    spec = task.policy_features()
    action = result.policy.predict(eps[-1].states[0])
    assert action.shape == (task.action_dim,) and np.all(np.abs(action) <= 1.0)
    assert spec.state_size == eps[0].states.shape[1]


@pytest.mark.parametrize("method", learner_names())
def test_every_learner_learns_a_reward(taught, method):
    ref, task, result = taught
    spec = task.reward_features()
    reward = get_learner(method).learn([result.session], spec)
    assert reward.task == task.name and reward.task_hash == task.source_hash
    assert reward.spec.same_as(spec)
    assert np.all(np.isfinite(reward.w))
    r = reward.batch(result.session.episodes[-1].states)
    assert r.shape == (result.session.episodes[-1].length,) and np.all(np.isfinite(r))


def test_training_runs_under_the_taught_reward(taught):
    ref, task, result = taught
    config = TrainConfig(task=ref, reward=result.reward.to_dict(), reward_name="soap",
                         episodes=4, eval_every=2, max_steps=SHORT)
    theta = result.policy.theta.ravel()
    if make_rollout(config).n_params == theta.size:  # the RL policy is the taught one: reuse it
        config = replace(config, init_theta=tuple(theta))
    run = run_training(config, 0)
    assert run.steps.shape == (4,) and np.all((run.steps >= 1) & (run.steps <= SHORT))
    assert np.all(np.isfinite(run.returns)) and np.all(np.isfinite(run.eval_env_returns))
    if config.init_theta is not None:
        # The first evaluation is the taught policy itself, on the rollout's env.
        assert run.final_theta.shape == theta.shape
        # The reuse protocol: episode 0 rolls the taught policy out unperturbed, into the search.
        assert run.steps[0] == run.eval_steps[0] and run.returns[0] == run.eval_returns[0]


@pytest.mark.parametrize("ref", TASKS, ids=_id)
def test_keyboard_window_teaches_an_episode_headless(ref, tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.delenv("SOAPRL_KEYS", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "no-config"))
    task = get_task(ref)
    frames, scripts = [], []

    def on_frame(teacher, frame):
        scripts[0](teacher, frame)
        if frame.phase == "step" and frame.step in (1, SHORT - 1):
            frames.append(teacher.snapshot())

    options = {"max_steps": SHORT}
    person = KeyboardTeacher.for_task(task, speed=1e4, env_options=options, on_frame=on_frame)
    # The first direction key the task's window offers (from the task file's keys, if any).
    direction, (dim, sign) = next(iter(person.view.directions.items()))
    if task.keys:
        assert dict(person.view.directions) == dict(task.keys)
    scripts.append(ScriptedKeys([
        {"action": "continue", "kind": "tap", "episode": 0, "phase": "ready"},
        {"action": direction, "kind": "press", "episode": 0, "step": 3},
        {"action": direction, "kind": "release", "episode": 0, "step": 6},
        {"action": "finish", "kind": "tap", "episode": 0, "phase": "green_light"},
    ]))
    try:
        result = teach(TeachConfig(task=ref, teacher="keyboard", env_options=options),
                       tmp_path / "k.db", teacher=person)
    finally:
        person.close()
        pygame.display.quit()
    (ep,) = result.session.episodes
    want = np.zeros((ep.length, task.action_dim), dtype=np.int8)
    want[3:6, dim] = sign
    np.testing.assert_array_equal(ep.corrections, want)
    assert ep.green_light
    # The window showed the task (not a blank picture) and the picture moved with the env.
    assert len(frames) == 2 and frames[0].std() > 0
    if ep.length == SHORT:
        assert np.any(frames[0] != frames[1])
