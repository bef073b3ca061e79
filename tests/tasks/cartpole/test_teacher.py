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


def _states_episode(states, index=0):
    s = np.asarray(states, dtype=float)
    n = len(s)
    return Episode(index, s, np.zeros((n, 1)), np.zeros((n, 1), np.int8), float(n), True)


def test_the_steady_criterion_ranks_calm_above_long():
    from soaprl.tasks.cartpole.teacher import steadiness

    params = ContinuousCartPoleEnv().params
    calm = _states_episode(np.zeros((50, 4)))
    drifting = _states_episode(np.tile([1.2, 0.0, 0.1, 0.0], (400, 1)))
    # (1.2 / 2.4)^2 + (0.1 / theta_max)^2 per step.
    assert steadiness(drifting.states, params) == pytest.approx(0.25 + (0.1 / params.theta_threshold) ** 2)
    steps = _teacher(TeacherNoise(preference_mistake=0.0))
    steady = _teacher(TeacherNoise(preference_mistake=0.0, criterion="steady"))
    # Steps balanced prefers the long drifting episode; "steady" the short calm one.
    assert steps.preference(drifting, calm) == 1 and steady.preference(drifting, calm) == -1
    assert _teacher(TeacherNoise(criterion="steps")).outcome(drifting) == 400.0


def test_an_unknown_criterion_or_anticipation_without_a_model_is_refused():
    from soaprl.teachers.base import ReferenceTeacher

    with pytest.raises(SoaprlError, match="choose from steps, steady"):
        _teacher(TeacherNoise(criterion="pretty"))
    with pytest.raises(SoaprlError, match="cannot anticipate"):
        ReferenceTeacher(lambda s: np.zeros(1), TeacherNoise(delay_steps=2, anticipate=True),
                         np.random.default_rng(0), outcome=len, satisfied=bool)
    with pytest.raises(SoaprlError, match="choose from none"):
        ReferenceTeacher(lambda s: np.zeros(1), TeacherNoise(criterion="steady"),
                         np.random.default_rng(0), outcome=len, satisfied=bool)


def test_the_anticipating_teacher_corrects_the_predicted_present():
    from soaprl.tasks.cartpole.teacher import LinearizedModel

    noise = TeacherNoise(feedback_p0=1.0, flip_prob=0.0, delay_steps=3, dead_zone=0.0, anticipate=True)
    t = _teacher(noise)
    model = LinearizedModel(ContinuousCartPoleEnv().params)
    s0 = np.array([0.0, 0.0, 0.0, -0.6])
    t.start_episode(0, s0)
    states = [s0, np.array([0.0, 0.0, -0.012, -0.62]), np.array([0.0, 0.0, -0.025, -0.65]),
              np.array([0.0, 0.1, -0.04, -0.7]), np.array([0.01, 0.2, -0.05, -0.7])]
    actions = [0.3, -0.2, 0.5, -0.4, 0.1]
    hs = [t.correction(s, np.array([a]))[0] for s, a in zip(states, actions, strict=True)]
    # From the first step on (no silent start): before anything is perceived, it predicts from
    # the known start (zero actions in the first episode) and judges against zero.
    for step in range(3):
        expected = np.sign(t.controller(model(s0, [np.zeros(1)] * step))[0])
        assert hs[step] == expected
    # Then it perceives step t - 3 and predicts 3 steps ahead, holding the action it saw.
    for step in (3, 4):
        seen_s, seen_a = states[step - 3], np.array([actions[step - 3]])
        diff = t.controller(model(seen_s, [seen_a] * 3))[0] - seen_a[0]
        assert hs[step] == np.sign(diff)
    # Next episode: the first steps are predicted with the actions seen at them last time.
    t.start_episode(1, s0)
    h = t.correction(s0, np.array([0.0]))[0]
    assert h == np.sign(t.controller(s0)[0] - actions[0])
    h = t.correction(states[1], np.array([0.0]))[0]
    assert h == np.sign(t.controller(model(s0, [np.array([actions[0]])]))[0] - actions[1])


def test_the_anticipating_preset_corrects_the_present_and_keeps_the_others():
    a, h = preset("human-like-anticipating", dt=0.02), preset("human-like", dt=0.02)
    assert a.delay_steps == h.delay_steps == 10 and a.anticipate and not h.anticipate
    assert not a.corrections_lag and h.corrections_lag and not preset("noisy").corrections_lag


def test_the_anticipating_teacher_gets_run_2_going():
    # The paper's chained runs from the fixed starts: the delayed teacher that judges old
    # states never balances run 2 within 60 episodes (benchmarks/teaching_episodes.py: 0/10);
    # the anticipating one does, with COACH crediting the present step.
    import tempfile
    from pathlib import Path

    from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
    from soaprl.teaching import TeachConfig, teach

    with tempfile.TemporaryDirectory() as tmp:
        reward = None
        for run, (s0, budget) in enumerate(zip(PAPER_INIT_STATES, (40, 60), strict=True)):
            cfg = TeachConfig(teacher="human-like-anticipating", seed=3, max_episodes=budget,
                              env_options={"init_state": s0})
            r = teach(cfg, Path(tmp) / f"{run}.db", init_reward=reward)
            reward = r.reward
            assert r.solved and len(r.session.episodes) <= budget
        assert r.session.config["coach_resolved"]["credit_delays"] == [0]


def test_teach_cli_takes_a_criterion(tmp_path):
    from soaprl.store.sessions import read_session
    from tests.conftest import assert_one_line_error, run_cli

    bad = tmp_path / "bad.db"
    proc = run_cli("teach", "cartpole", "--criterion", "pretty", "--session", str(bad))
    assert_one_line_error(proc)
    assert "steady" in proc.stderr and not bad.exists()
    good = tmp_path / "good.db"
    proc = run_cli("teach", "cartpole", "--criterion", "steady", "--max-episodes", "3",
                   "--session", str(good), "--json")
    assert proc.returncode == 0, proc.stderr
    assert read_session(good).config["config"]["criterion"] == "steady"
