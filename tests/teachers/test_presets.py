"""The literature's teacher presets (B-Pref's preference models, D-COACH's corrections): statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.teachers.base import BPREF_PRESETS, PRESETS, ReferenceTeacher, TeacherNoise, myopic_score, preset
from soaprl.trajectory import Episode


def _episode(length: int, index: int = 0) -> Episode:
    z = np.zeros((length, 1))
    return Episode(index=index, states=z, actions=z, corrections=z.astype(np.int8),
                   baseline_return=float(length), terminated=False)


def _teacher(noise: TeacherNoise, seed: int = 0, outcome=lambda ep: ep.baseline_return) -> ReferenceTeacher:
    return ReferenceTeacher(lambda s: np.zeros(1), noise, np.random.default_rng(seed), outcome=outcome,
                            satisfied=lambda ep: False)


def _binomial_ok(k: int, n: int, p: float, z: float = 4.0) -> bool:
    # Within z standard deviations of n p (false alarm ~ 6e-5 at z = 4).
    return abs(k - n * p) <= z * math.sqrt(n * p * (1 - p))


def test_every_bpref_preset_has_its_published_parameter():
    assert BPREF_PRESETS == ("bpref-oracle", "bpref-stochastic", "bpref-myopic", "bpref-skip", "bpref-equal",
                             "bpref-mistake")
    assert PRESETS["bpref-stochastic"].preference_beta == 1.0
    assert PRESETS["bpref-myopic"].preference_gamma == 0.9
    assert PRESETS["bpref-skip"].skip_eps == 0.1
    assert PRESETS["bpref-equal"].equal_eps == 0.1
    assert PRESETS["bpref-mistake"].preference_mistake == 0.1
    oracle = PRESETS["bpref-oracle"]
    assert (oracle.preference_mistake, oracle.preference_beta, oracle.preference_gamma, oracle.skip_eps,
            oracle.equal_eps) == (0.0, 0.0, 1.0, 0.0, 0.0)
    assert [PRESETS[f"mistake-{p}"].preference_mistake for p in (0, 5, 10, 20)] == [0, 0.05, 0.1, 0.2]


@pytest.mark.parametrize("name,rate", [("mistake-0", 0.0), ("mistake-5", 0.05), ("mistake-10", 0.1),
                                       ("mistake-20", 0.2), ("bpref-mistake", 0.1)])
def test_mistake_rate_within_a_binomial_bound(name, rate):
    teacher = _teacher(preset(name), seed=7)
    n = 4000
    wrong = sum(teacher.preference(_episode(100 + (k % 50)), _episode(10)) == -1 for k in range(n))
    assert _binomial_ok(wrong, n, rate) if rate > 0 else wrong == 0


def test_stochastic_teacher_follows_the_softmax_of_the_outcomes():
    teacher = _teacher(preset("bpref-stochastic"), seed=3)
    n = 4000
    for gap in (0.5, 2.0):  # P(better preferred) = sigmoid(beta gap), beta = 1
        hits = 0
        for _ in range(n):
            teacher.outcome = lambda ep, g=gap: ep.baseline_return * g
            hits += teacher.preference(_episode(2), _episode(1)) == 1
        assert _binomial_ok(hits, n, 1.0 / (1.0 + math.exp(-gap)))


def test_myopic_teacher_weighs_the_last_steps():
    gamma = 0.9
    assert myopic_score(10.0, 10, gamma) == pytest.approx(sum(gamma ** (9 - t) for t in range(10)))
    assert myopic_score(7.0, 3, 1.0) == 7.0
    # +1 per step (the cart-pole's steps): 60 steps beat 50 by the plain outcome, but by
    # gamma^50 ~ 0.005 in the myopic score.
    rational = _teacher(preset("bpref-oracle"))
    myopic = _teacher(preset("bpref-myopic"))
    assert rational.preference(_episode(60), _episode(50)) == 1
    assert myopic.preference(_episode(60), _episode(50)) == 1
    # An outcome that is not +1 per step: per step it is worse, so the myopic teacher, who
    # sees mostly the last ~10 steps, prefers the short episode with the higher per-step score.
    score = {60: 60.0, 20: 40.0}
    for t in (rational, myopic):
        t.outcome = lambda ep: score[ep.length]
    assert rational.preference(_episode(60), _episode(20)) == 1
    assert myopic.preference(_episode(60), _episode(20)) == -1


def test_skip_and_equal_thresholds_scale_with_the_recent_mean_outcome():
    skip = _teacher(preset("bpref-skip"))
    for _ in range(8):
        assert skip.preference(_episode(1000), _episode(1000)) == 0  # a tie
    # The last 10 outcomes (this one included) average ~906: the threshold is ~91.
    assert skip.preference(_episode(60), _episode(20)) == 0  # both below: skipped
    assert skip.preference(_episode(1000), _episode(60)) == 1
    skip2 = _teacher(preset("bpref-skip"))
    assert skip2.preference(_episode(1000), _episode(20)) == 1  # one above: asked
    equal = _teacher(preset("bpref-equal"))
    for _ in range(9):
        equal.preference(_episode(1000), _episode(1000))
    assert equal.preference(_episode(1040), _episode(1000)) == 0  # 40 < 0.1 * ~1000
    assert equal.preference(_episode(1300), _episode(1000)) == 1


def test_equal_overrides_a_mistake():
    noise = TeacherNoise(flip_prob=0.0, preference_mistake=1.0, equal_eps=0.1)
    t = _teacher(noise)
    assert t.preference(_episode(1001), _episode(1000)) == 0
    assert t.preference(_episode(2000), _episode(1000)) == -1  # not equal: flipped


def test_dcoach_feedback_rate_decays_per_episode():
    noise = preset("d-coach")
    got = (noise.feedback_p0, noise.feedback_decay, noise.decay_per, noise.dead_zone)
    assert got == (0.6, 3e-4, "episode", 0.0)
    n = 3000
    for episode, flip in ((0, 0.1), (2000, 0.1), (0, 0.3)):
        t = ReferenceTeacher(lambda s: np.array([1.0, -1.0]), TeacherNoise(
            feedback_p0=0.6, feedback_decay=3e-4, decay_per="episode", flip_prob=flip, dead_zone=0.0),
            np.random.default_rng(episode + int(10 * flip)), outcome=lambda ep: 0.0,
            satisfied=lambda ep: False)
        t.start_episode(episode, np.zeros(1))
        hs = np.array([t.correction(np.zeros(1), np.zeros(2)) for _ in range(n)])
        given = np.any(hs != 0, axis=1)
        assert _binomial_ok(int(given.sum()), n, 0.6 * math.exp(-3e-4 * episode))
        # h = sign(a_teacher - a_agent) = (+1, -1), each dimension flipped independently.
        for d, sign in ((0, 1), (1, -1)):
            flipped = int((hs[given, d] == -sign).sum())
            assert _binomial_ok(flipped, int(given.sum()), flip)


def test_bad_settings_are_refused():
    with pytest.raises(SoaprlError, match="preference_gamma"):
        TeacherNoise(preference_gamma=0.0)
    with pytest.raises(SoaprlError, match="decay_per"):
        TeacherNoise(decay_per="hour")
    with pytest.raises(SoaprlError, match="skip_eps"):
        TeacherNoise(skip_eps=1.5)


def test_noisy_and_oracle_streams_are_unchanged():
    # The models added one draw only where beta > 0: the old presets' preferences are as before.
    t = _teacher(preset("noisy"), seed=11)
    rng = np.random.default_rng(11)
    for k in range(200):
        want = 1 if rng.random() >= 0.05 else -1
        assert t.preference(_episode(50 + k), _episode(10)) == want


def test_a_task_files_myopic_teacher_weighs_the_envs_own_step_rewards():
    from pathlib import Path

    from soaprl.policy import LinearPolicy
    from soaprl.task import get_task
    from soaprl.teaching import run_episode

    task = get_task(Path(__file__).resolve().parents[2] / "examples" / "pendulum" / "pendulum.toml")
    env = task.make_env(**task.default_env_options)
    teacher = task.make_teacher(preset("bpref-myopic"), np.random.default_rng(0), env)
    policy = LinearPolicy(task.policy_features(), action_dim=1)
    policy.theta[:] = 0.3
    ep = run_episode(env, policy, None, None, 0)
    rewards = teacher.step_rewards(ep)
    assert rewards.shape == (ep.length,) and rewards.sum() == pytest.approx(ep.baseline_return, rel=1e-12)
    assert np.ptp(rewards) > 0  # not the outcome spread evenly
    weights = 0.9 ** np.arange(ep.length - 1, -1, -1.0)
    assert teacher._myopic(ep, ep.baseline_return) == pytest.approx(float(rewards @ weights))
