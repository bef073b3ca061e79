"""The absorbing end of episode: Phi_abs, the shift the RL kernels run on, the reward file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.objectives.absorbing import episode_phi
from soaprl.objectives.learners import get_learner, trajectory_features
from soaprl.objectives.reward import REWARD_FORMAT, REWARD_KIND, LinearReward

from .synth import make_session, small_spec


def test_absorbing_phi_appends_the_padded_steps() -> None:
    spec = small_spec()
    states = np.random.default_rng(0).uniform(-1, 1, size=(30, 2))
    phi = episode_phi(spec, states, 100)
    np.testing.assert_array_equal(phi[:-1], spec.summed(states))
    assert phi[-1] == 70.0
    # Normalized features: every padded episode has the same L1 mass, the horizon.
    assert phi.sum() == pytest.approx(100.0)
    np.testing.assert_array_equal(episode_phi(spec, states, None), spec.summed(states))
    assert episode_phi(spec, states, 30)[-1] == 0.0  # an episode that reached the cap


def test_return_with_absorbing_equals_shifted_weights_plus_constant() -> None:
    spec = small_spec()
    rng = np.random.default_rng(1)
    reward = LinearReward(spec, rng.normal(size=spec.n_features), "synthetic", scale=0.3,
                          w_abs=-0.7, horizon=50)
    for length in (1, 17, 50):
        states = rng.uniform(-1, 1, size=(length, 2))
        # The reference: the living steps, then H - t_end steps in the absorbing state, in Python.
        direct = sum(0.3 * float(reward.w @ spec(s)) for s in states) + 0.3 * -0.7 * (50 - length)
        w_step, offset = reward.step_weights()
        shifted = sum(float(w_step @ spec(s)) for s in states) + offset
        assert shifted == pytest.approx(direct, rel=1e-12, abs=1e-12)
        assert reward.episode_return(states) == pytest.approx(direct, rel=1e-12, abs=1e-12)
        assert reward.step_reward(states).sum() + offset == pytest.approx(direct, rel=1e-12)
    plain = LinearReward(spec, reward.w, "synthetic", scale=0.3)
    w_step, offset = plain.step_weights()
    np.testing.assert_array_equal(w_step, plain.effective_w)
    assert offset == 0.0


def test_compiled_cartpole_rollout_with_absorbing_matches_the_python_loop() -> None:
    from soaprl.policy import LinearPolicy
    from soaprl.task import get_task
    from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
    from soaprl.tasks.cartpole.physics import CartPoleParams
    from soaprl.tasks.cartpole.reference import reference_episode
    from soaprl.tasks.cartpole.rollout import CartPoleRollout

    task = get_task("cartpole")
    rspec = task.reward_features()
    rng = np.random.default_rng(2)
    reward = LinearReward(rspec, rng.uniform(0.0, 1.0, rspec.n_features), "cartpole",
                          w_abs=2.0, horizon=300)
    s0 = np.array([0.0, 0.0, 0.0, 0.05])
    rollout = CartPoleRollout(CartPoleParams(), s0, reward=reward, max_steps=300)
    for trial in range(3):
        theta = rng.normal(0.0, 0.5, rollout.n_params)
        out = rollout.run(theta)
        env = ContinuousCartPoleEnv(max_steps=300)
        ref = reference_episode(env, LinearPolicy(rollout.policy_spec, theta), reward, init_state=s0)
        assert out.steps == ref.steps
        assert out.steps < 300 or trial > 0  # a random policy falls: the padding is exercised
        assert out.ret == pytest.approx(ref.ret, rel=1e-9)


def test_learners_learn_an_absorbing_weight() -> None:
    rng = np.random.default_rng(3)
    spec = small_spec()
    session = make_session(rng, spec)
    horizon = max(ep.length for ep in session.episodes)
    tf = trajectory_features([session], spec, horizon)
    assert tf.features[0].shape[1] == spec.n_features + 1 and tf.t_ref == horizon
    for method in ("soap", "perceptron", "bt", "reirl"):
        plain = get_learner(method, {"absorbing": False}).learn([session], spec)
        padded = get_learner(method, {"absorbing": True}).learn([session], spec)
        assert not plain.absorbing and plain.w_abs is None
        assert padded.absorbing and padded.horizon == horizon and np.isfinite(padded.w_abs)
        # Episodes get longer as they get better here: ending early is worth less than living.
        assert padded.w_abs < padded.w.max(), method


def test_reward_file_round_trip_and_the_old_format(tmp_path) -> None:
    spec = small_spec()
    reward = LinearReward(spec, np.arange(spec.n_features, dtype=float), "synthetic",
                          method="bt", scale=0.5, w_abs=-1.5, horizon=200)
    path = reward.save(tmp_path / "r.json")
    back = LinearReward.load(path)
    assert back.w_abs == -1.5 and back.horizon == 200 and back.absorbing
    assert back.identity_hash() == reward.identity_hash()
    doc = json.loads(path.read_text())
    assert doc["format_version"] == REWARD_FORMAT == 2 and doc["kind"] == REWARD_KIND
    # A format-1 file (no absorbing end) still reads, and keeps its identity.
    plain = LinearReward(spec, reward.w, "synthetic", scale=0.5)
    old = plain.to_dict()
    assert "absorbing" not in old
    (tmp_path / "old.json").write_text(json.dumps(
        {**old, "kind": REWARD_KIND, "format_version": 1, "soaprl_version": "0.1.0"}))
    read = LinearReward.load(tmp_path / "old.json")
    assert not read.absorbing and read.identity_hash() == plain.identity_hash()


def test_absorbing_needs_normalized_features_and_both_fields() -> None:
    raw = RBFSpec.grid(dims=(0,), lows=(-1.0,), highs=(1.0,), counts=(4,), state_size=1,
                       normalized=False)
    with pytest.raises(SoaprlError, match="normalized"):
        LinearReward(raw, np.zeros(4), "synthetic", w_abs=0.0, horizon=10)
    with pytest.raises(SoaprlError, match="both"):
        LinearReward(small_spec(), np.zeros(25), "synthetic", w_abs=0.0)


@pytest.mark.parametrize("engine", ["lanes", "scalar"])
def test_the_cartpole_batch_path_reports_absorbing_returns_like_the_per_run_path(engine: str) -> None:
    from soaprl.rl.training import TrainConfig, run_training
    from soaprl.tasks.cartpole.batch import run_training_batch
    from tests.tasks.cartpole.test_batch import _assert_same, _learned

    body = {**_learned(), "absorbing": {"w": 0.25, "horizon": 5000}}
    config = TrainConfig(reward=body, reward_name="shaped-absorbing", episodes=40, eval_every=20)
    runs = [0, 2]
    want = [run_training(config, i) for i in runs]
    _assert_same(run_training_batch(config, runs, engine=engine), want)
    # Every reported return holds the constant H w_abs: a failed rollout of t steps gets
    # sum_t (w - w_abs) . phi + 5000 * 0.25, far above what its t living steps pay alone.
    short = [(s, r) for w in want for s, r in zip(w.steps, w.returns, strict=True) if s < 100]
    assert short and all(r > 0.25 * (5000 - 100) - 2.0 * s for s, r in short)
