"""The simulated LQR teacher and its noise model."""

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.tasks.cartpole.env import ContinuousCartPoleEnv
from soaprl.tasks.cartpole.teacher import LQRController, make_cartpole_teacher
from soaprl.teachers.base import TeacherNoise, preset
from soaprl.trajectory import Episode


def _teacher(noise, seed=0):
    return make_cartpole_teacher(noise, np.random.default_rng(seed), ContinuousCartPoleEnv())


def _episode(length, index=0):
    z = np.zeros((length, 4))
    return Episode(index, z, np.zeros((length, 1)), np.zeros((length, 1), np.int8), float(length), True)


def test_lqr_balances_from_the_paper_starts():
    for s0 in ((0, 0, 0, 0.01), (0, 0, 0, -0.6)):
        env = ContinuousCartPoleEnv(init_state=s0)
        ctrl = LQRController(env.params)
        obs, _ = env.reset()
        for _ in range(5000):
            obs, _, term, trunc, _ = env.step(ctrl(obs))
            assert not term
            if trunc:
                break
        assert env.steps == 5000


def test_oracle_corrects_toward_reference_outside_dead_zone():
    t = _teacher(TeacherNoise(feedback_p0=1.0, flip_prob=0.0, dead_zone=0.1))
    s = np.array([0.0, 0.0, 0.05, 0.0])
    a_ref = t.controller(s)[0]
    assert t.correction(s, np.array([a_ref - 0.5]))[0] == 1
    assert t.correction(s, np.array([a_ref + 0.5]))[0] == -1
    assert t.correction(s, np.array([a_ref + 0.05]))[0] == 0


def test_flip_rate_and_feedback_schedule():
    n = 4000
    t = _teacher(TeacherNoise(feedback_p0=1.0, feedback_decay=0.0, flip_prob=0.2, dead_zone=0.0))
    s = np.array([0.0, 0.0, 0.05, 0.0])
    hs = np.array([t.correction(s, np.array([-1.0]))[0] for _ in range(n)])
    assert abs(np.mean(hs == -1) - 0.2) < 0.03
    t = _teacher(TeacherNoise(feedback_p0=0.6, feedback_decay=0.001, flip_prob=0.0, dead_zone=0.0))
    hs = np.array([t.correction(s, np.array([-1.0]))[0] for _ in range(n)])
    t_early, t_late = np.arange(500), np.arange(n - 500, n)
    expected_early = np.mean(0.6 * np.exp(-0.001 * t_early))
    expected_late = np.mean(0.6 * np.exp(-0.001 * t_late))
    assert abs(np.mean(hs[:500] != 0) - expected_early) < 0.07
    assert abs(np.mean(hs[-500:] != 0) - expected_late) < 0.03


def test_reaction_delay_judges_the_old_step():
    t = _teacher(TeacherNoise(feedback_p0=1.0, flip_prob=0.0, delay_steps=3, dead_zone=0.0))
    t.start_episode(0, np.zeros(4))
    s = np.array([0.0, 0.0, 0.05, 0.0])
    out = [t.correction(s, np.array([a]))[0] for a in (-1.0, -1.0, -1.0, -1.0, 1.0, 1.0, 1.0, 1.0)]
    # The first three steps are still in the teacher's head; then each h judges step t - 3.
    assert out[:3] == [0, 0, 0] and out[3:] == [1, 1, 1, 1, -1]


def test_preferences_mistakes_and_ties():
    t = _teacher(TeacherNoise(preference_mistake=0.0, equal_threshold=5))
    assert t.preference(_episode(100), _episode(50)) == 1
    assert t.preference(_episode(50), _episode(100)) == -1
    assert t.preference(_episode(52), _episode(50)) == 0
    t = _teacher(TeacherNoise(preference_mistake=0.3), seed=1)
    prefs = [t.preference(_episode(100), _episode(50)) for _ in range(2000)]
    assert abs(np.mean(np.array(prefs) == -1) - 0.3) < 0.04


def test_green_light_at_cap_or_patience():
    t = _teacher(TeacherNoise(max_episodes=3))
    done = _episode(5000)
    done = Episode(0, done.states, done.actions, done.corrections, 5000.0, terminated=False)
    assert t.green_light([done])
    assert not t.green_light([_episode(10), _episode(20)])
    assert t.green_light([_episode(10), _episode(20), _episode(30)])


def test_presets():
    assert preset("oracle").flip_prob == 0 and preset("oracle").preference_mistake == 0
    noisy = preset("noisy")
    assert noisy.flip_prob == 0.1 and noisy.preference_mistake == 0.05 and noisy.delay_steps == 0
    assert preset("human-like", dt=0.02).delay_steps == 10
    assert preset("human-like", dt=1 / 30).delay_steps == 6
    with pytest.raises(SoaprlError):
        preset("expert")
    with pytest.raises(SoaprlError):
        TeacherNoise(flip_prob=1.5)
