"""examples/reacher: the task files load (one with state-action reward features), the
reference controller reaches, and the normalized step teaches it to reach alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import soaprl  # noqa: E402
from soaprl.task import get_task  # noqa: E402
from soaprl.teachers.base import preset  # noqa: E402

FOLDER = Path(__file__).resolve().parents[2] / "examples" / "reacher"


def test_the_task_files_and_the_reference_controller():
    task = get_task(str(FOLDER / "reacher.toml"))
    assert task.policy_features().n_features == 70 and task.max_steps == 100
    effort = get_task(str(FOLDER / "reacher_effort.toml"))
    assert effort.reward_features().action_size == 2
    env = task.make_env()
    teacher = task.make_teacher(preset("oracle"), np.random.default_rng(0), env)
    s, _ = env.reset()
    for _ in range(100):
        s, *_ = env.step(teacher.controller(s))
    assert np.linalg.norm(s[8:10]) < 0.02


def test_taught_to_reach_alone(tmp_path):
    r = soaprl.teach(str(FOLDER / "reacher.toml"), teacher="noisy", seed=2,
                     session=tmp_path / "s.db", max_episodes=30)
    assert r.session.config.get("approved_episode") is not None and r.alone.all_solved
