"""LinearPolicy and COACH (Algorithm 2)."""

import numpy as np
import pytest

from soaprl.coach import Coach, CoachConfig
from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.policy import LinearPolicy
from soaprl.tasks.cartpole.features import cartpole_policy_features


def test_policy_clips_and_round_trips(tmp_path):
    spec = cartpole_policy_features()
    theta = np.random.default_rng(0).normal(scale=5, size=(2, spec.n_features))
    pol = LinearPolicy(spec, theta)
    a = pol.predict(np.zeros(4))
    assert a.shape == (2,) and np.all(np.abs(a) <= 1)
    pol.save(tmp_path / "p.json")
    again = LinearPolicy.load(tmp_path / "p.json")
    np.testing.assert_array_equal(again.theta, theta)
    np.testing.assert_array_equal(again.predict(np.ones(4)), pol.predict(np.ones(4)))


def test_policy_rejects_wrong_shape():
    with pytest.raises(SoaprlError):
        LinearPolicy(cartpole_policy_features(), np.zeros((1, 10)))


def test_one_update_matches_algorithm_2():
    spec = cartpole_policy_features()
    pol = LinearPolicy(spec, action_dim=2)
    cfg = CoachConfig(error_magnitude=2.0, beta=0.4, credit_delays=(0,))
    coach = Coach(pol, cfg)
    f = spec(np.array([0.1, 0.0, 0.02, -0.1]))
    coach.step(f, np.array([1, 0], dtype=np.int8))
    psi = 0.4 * 1.0 * f  # H was 0
    alpha = min(abs(psi @ f) + 0.05, 1.0)
    np.testing.assert_allclose(coach.psi[0], psi)
    np.testing.assert_allclose(pol.theta[0], alpha * 1 * 2.0 * f)
    assert not np.any(pol.theta[1]) and not np.any(coach.psi[1])


def test_credit_assignment_uses_the_delayed_features():
    spec = RBFSpec.grid((0,), (-1,), (1,), (5,), state_size=1)
    pol = LinearPolicy(spec)
    coach = Coach(pol, CoachConfig(credit_delays=(2, 3), credit_weights=(1.0, 3.0)))
    feats = [spec(np.array([x])) for x in (-1.0, -0.5, 0.0, 0.5)]
    for f in feats[:-1]:
        coach.step(f, np.zeros(1, dtype=np.int8))
    coach.step(feats[-1], np.ones(1, dtype=np.int8))
    credited = 0.25 * feats[1] + 0.75 * feats[0]
    direction = pol.theta[0] / np.linalg.norm(pol.theta[0])
    np.testing.assert_allclose(direction, credited / np.linalg.norm(credited))


def test_coach_learns_a_target_from_sign_corrections():
    spec = RBFSpec.grid((0,), (-1,), (1,), (9,), state_size=1)
    pol = LinearPolicy(spec)
    coach = Coach(pol, CoachConfig(credit_delays=(0,), error_magnitude=1.0))
    rng = np.random.default_rng(0)
    target = lambda x: 0.6 * np.sin(2 * x)  # noqa: E731
    for _ in range(3000):
        x = rng.uniform(-1, 1, 1)
        f = spec(x)
        a = pol.act_features(f)[0]
        diff = target(x[0]) - a
        coach.step(f, np.array([np.sign(diff) if abs(diff) > 0.05 else 0], dtype=np.int8))
    xs = np.linspace(-0.8, 0.8, 17)
    err = np.abs([pol.predict(np.array([x]))[0] - target(x) for x in xs])
    assert err.mean() < 0.1


def test_resolved_credit_window():
    cfg = CoachConfig()
    assert cfg.resolved(0.02, teacher_reacts_late=False).credit_delays == (0,)
    late = cfg.resolved(0.02, teacher_reacts_late=True).credit_delays
    assert late[0] == 5 and late[-1] == 15
    with pytest.raises(SoaprlError):
        Coach(LinearPolicy(cartpole_policy_features()), cfg)
