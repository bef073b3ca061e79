"""The reuse protocol: RL from a taught policy rolls it out first and explores less; it keeps the task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.rl.training import REUSE_EXPLORATION, TrainConfig, run_training
from tests.rl.helpers import lqr_theta

REPO = Path(__file__).resolve().parents[2]


def _reuse(**kwargs) -> TrainConfig:  # noqa: ANN003
    theta = tuple(float(v) for v in lqr_theta())
    return TrainConfig(scenario="heavy-pole-teach-start", init_theta=theta, max_steps=500, **kwargs)


def test_reuse_runs_roll_the_start_out_and_scale_exploration():
    config = _reuse(episodes=10, eval_every=5)
    assert config.start_rolled_out and config.exploration_scale == REUSE_EXPLORATION
    opts, run = config.search_options, config.run_search_options
    assert run["sigma"] == pytest.approx(opts["sigma"] * REUSE_EXPLORATION)
    assert run["sigma_min"] == pytest.approx(opts["sigma_min"] * REUSE_EXPLORATION)
    scratch = TrainConfig(episodes=10)
    assert not scratch.start_rolled_out and scratch.exploration_scale == 1.0
    assert "reuse_exploration" not in scratch.to_dict()  # scratch configs keep their hash
    assert config.to_dict()["reuse_exploration"] == REUSE_EXPLORATION
    assert TrainConfig.from_dict(config.to_dict()).config_hash() == config.config_hash()
    assert _reuse(episodes=10, roll_out_start=False).start_rolled_out is False
    with pytest.raises(SoaprlError, match="reuse_exploration"):
        _reuse(reuse_exploration=0.0)


def test_the_first_episode_is_the_taught_policy_on_both_paths():
    from soaprl.tasks.cartpole.batch import run_training_batch

    config = _reuse(episodes=12, eval_every=4)
    one = run_training(config, 2)
    # Episode 0 rolls the taught policy out unperturbed: the same steps as its evaluation.
    assert one.steps[0] == one.eval_steps[0]
    for engine in ("scalar", "lanes"):
        many = run_training_batch(config, [2], engine=engine)[0]
        assert np.array_equal(many.steps, one.steps) and np.allclose(many.final_theta, one.final_theta)


def test_exploration_scale_changes_the_rollouts():
    a = run_training(_reuse(episodes=6, eval_every=6), 0)
    b = run_training(_reuse(episodes=6, eval_every=6, reuse_exploration=1.0), 0)
    assert a.steps[0] == b.steps[0]
    spread = [np.abs(r.final_theta - np.asarray(lqr_theta())).max() for r in (a, b)]
    assert 0 < spread[0] < spread[1]  # the mean moved less with less exploration


def test_rl_from_a_taught_pendulum_keeps_doing_the_task(tmp_path: Path):
    # The must-show on one example: the noisy teacher teaches the pendulum (seed 0); RL from
    # its policy under the env's reward keeps >= 90% of the taught score after 30 episodes.
    # Before the protocol (no roll-out of the start, scratch exploration) 5 of 10 such runs
    # fell below it (benchmarks/reuse_protocol.py).
    from soaprl.teaching import TeachConfig, teach

    task = str(REPO / "examples" / "pendulum" / "pendulum.toml")
    result = teach(TeachConfig(task=task, teacher="noisy", seed=0, max_episodes=60),
                   tmp_path / "s.db")
    assert result.solved
    theta = tuple(float(v) for v in result.policy.theta.reshape(-1))
    for run in range(3):
        r = run_training(TrainConfig(task=task, init_theta=theta, episodes=30, eval_every=30), run)
        taught, after = r.eval_env_returns[0], r.eval_env_returns[-1]
        assert after >= taught - 0.1 * abs(taught), (run, taught, after)
    old = [run_training(TrainConfig(task=task, init_theta=theta, episodes=30, eval_every=30,
                                    roll_out_start=False, reuse_exploration=1.0), run) for run in range(3)]
    assert any(r.eval_env_returns[-1] < r.eval_env_returns[0] - 0.1 * abs(r.eval_env_returns[0]) for r in old)
