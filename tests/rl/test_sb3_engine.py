"""The stable-baselines3 engines and the batched learned-reward VecEnv wrapper."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

import soaprl  # noqa: E402
from soaprl.errors import SoaprlError  # noqa: E402
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv  # noqa: E402
from soaprl.vec_wrappers import LearnedRewardVecEnv  # noqa: E402
from tests.conftest import assert_one_line_error  # noqa: E402

PENDULUM = Path(__file__).resolve().parents[2] / "examples" / "pendulum" / "pendulum.toml"
#: Tiny SAC: a few gradient steps early, small networks (the tests check plumbing, not learning).
TINY_SAC = {"learning_starts": 10, "batch_size": 16, "net_arch": [8, 8]}


def _reward(scale: float = 1.0, seed: int | None = None) -> soaprl.LinearReward:
    spec = soaprl.get_task("cartpole").reward_features()
    w = np.ones(spec.n_features) if seed is None else np.random.default_rng(seed).normal(size=spec.n_features)
    return soaprl.LinearReward(spec=spec, w=w, task="cartpole", method="made-up", scale=scale)


def test_vec_wrapper_matches_the_single_env_wrapper_across_resets():
    reward = _reward(seed=1)
    caps = (7, 11, 50)  # envs that finish at different steps, so auto-resets interleave

    def make(k: int) -> ContinuousCartPoleEnv:
        return ContinuousCartPoleEnv(max_steps=caps[k], init_state=(0.1 * k, 0.0, 0.0, 0.02 * k))

    venv = LearnedRewardVecEnv(DummyVecEnv([lambda k=k: make(k) for k in range(len(caps))]), reward)
    singles = [soaprl.LearnedReward(make(k), reward) for k in range(len(caps))]
    for env in singles:
        env.reset()
    venv.reset()
    rng = np.random.default_rng(0)
    resets = 0
    for _ in range(40):
        actions = rng.uniform(-1, 1, size=(len(caps), 1))
        _, rewards, dones, infos = venv.step(actions)
        for i, env in enumerate(singles):
            _, r, terminated, truncated, info = env.step(actions[i])
            assert rewards[i] == np.float32(r)
            assert infos[i]["learned_reward"] == pytest.approx(r, rel=1e-12, abs=1e-12)  # batched sums
            assert infos[i]["baseline_reward"] == info["baseline_reward"] == 1.0
            assert dones[i] == (terminated or truncated)
            if dones[i]:
                env.reset()
                resets += 1
    assert resets >= 5


def test_vec_wrapper_refuses_a_reward_of_another_state_size():
    pendulum = soaprl.get_task(PENDULUM)  # a 2-entry state; the cart-pole's has 4
    spec = pendulum.reward_features()
    alien = soaprl.LinearReward(spec=spec, w=np.zeros(spec.n_features), task=pendulum.name)
    with pytest.raises(SoaprlError, match="state"):
        LearnedRewardVecEnv(DummyVecEnv([ContinuousCartPoleEnv]), alien)


def test_sac_run_curves_under_a_learned_reward_are_stored_and_reproducible(tmp_path):
    # Normalized features sum to 1, so w = 1 with scale 2 pays exactly 2 per step: the
    # optimized return is twice the steps, the env's return (+1 a step) equals them.
    kwargs = dict(reward=_reward(scale=2.0), engine="sb3-sac", runs=2, episodes=4, eval_every=2,
                  max_steps=30, options=TINY_SAC)
    result = soaprl.train("cartpole", out=tmp_path / "results.db", **kwargs)
    for run in result.runs:
        assert run.steps.shape == run.env_returns.shape == (4,)
        assert np.all(run.steps <= 30) and np.array_equal(run.env_returns, run.steps)
        assert np.allclose(run.returns, 2 * run.steps)
        assert list(run.eval_episodes) == [0, 2, 4]
        assert np.allclose(run.eval_returns, 2 * run.eval_steps)
        assert np.array_equal(run.eval_env_returns, run.eval_steps)
        assert run.final_theta.size == 0 and run.restarts == 0
    assert not np.array_equal(result.runs[0].steps, result.runs[1].steps)  # two seeds
    again = soaprl.train("cartpole", **kwargs)  # computed afresh, not read back
    assert again.skipped == 0
    for a, b in zip(result.runs, again.runs, strict=True):
        assert np.array_equal(a.steps, b.steps) and np.array_equal(a.eval_steps, b.eval_steps)
    stored = soaprl.train("cartpole", out=tmp_path / "results.db", **kwargs)
    assert stored.skipped == 2


def test_ppo_with_several_envs_stops_at_the_episode_budget(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where SB3's default logger writes
    result = soaprl.train("cartpole", engine="sb3-ppo", episodes=5, eval_every=5, max_steps=20,
                          options={"n_envs": 3, "n_steps": 16, "batch_size": 16, "net_arch": [8]})
    run = result.runs[0]
    assert run.steps.shape == (5,) and list(run.eval_episodes) == [0, 5]
    assert result.config.to_dict()["search"]["n_envs"] == 3
    assert not list(tmp_path.glob("SB3-*")), "an SB3 log folder left in the temp dir"


def test_sb3_and_power_runs_in_one_store_and_one_figure(tmp_path):
    from soaprl.experiments.compare import plot_stored_runs, stored_curves

    store = tmp_path / "results.db"
    soaprl.train("cartpole", engine="sb3-sac", episodes=3, eval_every=3, max_steps=30,
                 options=TINY_SAC, out=store)
    soaprl.train("cartpole", episodes=3, eval_every=3, out=store)
    labels = [c.label for c in stored_curves(store)]
    assert labels == ["PoWER baseline", "SAC baseline"]
    paths = plot_stored_runs(store, tmp_path / "compare")
    assert all(p.stat().st_size > 1000 for p in paths)


def test_engine_settings_and_policy_reuse_are_checked():
    with pytest.raises(SoaprlError, match="bad sb3-sac setting"):
        soaprl.train("cartpole", engine="sb3-sac", episodes=1, options={"no_such_knob": 1})
    session_free = soaprl.LinearPolicy(soaprl.get_task("cartpole").policy_features())
    with pytest.raises(SoaprlError, match="neural policy from scratch"):
        soaprl.train("cartpole", engine="sb3-sac", episodes=1, init_policy=session_free)


def test_cli_train_with_sac(cli, tmp_path):
    out = tmp_path / "results.db"
    # The pendulum's 200-step cap keeps this short (a cart-pole evaluation may last 5000 steps).
    proc = cli("train", str(PENDULUM), "--engine", "sb3-sac", "--runs", "1", "--episodes", "1",
               "--eval-every", "1", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["engine"] == "sb3-sac" and summary["runs"] == 1 and out.exists()
    assert summary["mean_final_eval_steps"] == 200


def test_cli_unknown_engine_and_missing_sb3_are_one_line_errors(cli, tmp_path):
    out = tmp_path / "results.db"
    proc = cli("train", "cartpole", "--engine", "sb3-dqn", "--out", str(out))
    assert_one_line_error(proc)
    assert proc.returncode == 2 and "unknown engine" in proc.stderr
    # A stable_baselines3 that cannot be imported stands in for the extra not installed.
    blocker = tmp_path / "blocked" / "stable_baselines3"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('not installed')\n")
    proc = cli("train", "cartpole", "--engine", "sb3-sac", "--out", str(out),
               env={"PYTHONPATH": str(blocker.parent)})
    assert_one_line_error(proc)
    assert proc.returncode == 2 and "install soaprl[sb3]" in proc.stderr
    assert not out.exists()
