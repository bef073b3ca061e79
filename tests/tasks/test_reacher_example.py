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


def test_rl_under_the_learned_reward_keeps_the_taught_reach(tmp_path):
    # Seed 3 taught in 9 episodes; over the offset (dx, dy) its SOAP reward peaked 10 cm off the
    # target and RL fell from -7.7 to -13 within 20 episodes (issue 25). Over the distance, with
    # PoWER's floor at the start (the task file's [search]), it keeps the taught score.
    task = str(FOLDER / "reacher.toml")
    assert get_task(task).search_defaults["power"]["floor_at_start"] is True
    r = soaprl.teach(task, teacher="noisy", seed=3, session=tmp_path / "s.db", max_episodes=30)
    w = r.reward.effective_w
    assert np.argmax(w) == 0 and w[0] > w[3]  # it pays most at the target, less 15 cm off
    r.reward.save(tmp_path / "soap.json")
    result = soaprl.train(task, reward=tmp_path / "soap.json", init_policy=tmp_path / "s.db",
                          episodes=30, eval_every=10, seed=3)
    evals = result.runs[0].eval_env_returns
    assert min(evals) >= evals[0] - 0.1 * abs(evals[0]) and evals[-1] >= evals[0]


def test_consensus_keeps_the_reach_where_the_learned_reward_pays_for_leaving_it(tmp_path):
    # Seed 8: its SOAP reward pays more 10 cm off the target than at it; RL from the taught
    # policy under it fell from -6.4 to -14.9. Its bootstrap members do not all agree with
    # such moves, and with the task file's consensus = 1.0 RL keeps the taught reach.
    task = str(FOLDER / "reacher.toml")
    r = soaprl.teach(task, teacher="noisy", seed=8, session=tmp_path / "s.db", max_episodes=30)
    assert r.reward.ensemble is not None and len(r.reward.ensemble) == 32
    w = r.reward.effective_w
    assert np.argmax(w[:7]) > 0  # not at the target
    r.reward.save(tmp_path / "soap.json")
    evals = {}
    for consensus in (0.0, 1.0):
        result = soaprl.train(task, reward=tmp_path / "soap.json", init_policy=tmp_path / "s.db",
                              episodes=30, eval_every=10, seed=8, options={"consensus": consensus})
        evals[consensus] = result.runs[0].eval_env_returns
    kept = {c: min(e) >= e[0] - 0.1 * abs(e[0]) for c, e in evals.items()}
    assert kept == {0.0: False, 1.0: True}
