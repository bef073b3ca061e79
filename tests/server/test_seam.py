"""The one teaching loop: TeachingSession, which the window, the browser and teach() drive."""

from __future__ import annotations

import asyncio

import numpy as np

from soaprl.coach import Coach, CoachConfig
from soaprl.policy import LinearPolicy
from soaprl.server.client import SimulatedParticipant
from soaprl.store.sessions import read_session, verify_session
from soaprl.teachers.keys import KeyState
from soaprl.teaching import TeachConfig, TeachingSession, teach
from tests.server.conftest import ROOT


def test_driving_the_session_by_hand_gives_what_teach_records(tmp_path):
    config = TeachConfig(task="cartpole", teacher="noisy", seed=3, max_episodes=4)
    blocking = teach(config, tmp_path / "a.db").session
    session = TeachingSession(config, tmp_path / "b.db", simulated=True)
    teacher = session.simulated_teacher()
    while not session.finished:
        obs = session.begin_episode()
        teacher.start_episode(session.run.index, obs)
        while not session.step(teacher.correction(session.run.state, session.run.action)):
            pass
        ep = session.episode()
        pref = 0 if session.previous is None else teacher.preference(ep, session.previous)
        judged = session.end_episode(pref)
        session.commit(teacher.green_light([*session.episodes, judged]))
    by_hand = session.finish(teacher).session
    assert len(by_hand.episodes) == len(blocking.episodes)
    for a, b in zip(blocking.episodes, by_hand.episodes, strict=True):
        np.testing.assert_array_equal(a.corrections, b.corrections)
        np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(blocking.weights, by_hand.weights)
    np.testing.assert_array_equal(blocking.policy_theta, by_hand.policy_theta)


def test_a_late_correction_is_credited_from_the_frame_seen():
    rng = np.random.default_rng(0)
    feats = [rng.random(8) for _ in range(6)]
    cfg = CoachConfig(credit_delays=(0, 1))

    def coach() -> Coach:
        # The smallest policy COACH can update: 1 action over 8 features.
        policy = LinearPolicy.__new__(LinearPolicy)
        policy.theta = np.zeros((1, 8))
        return Coach(policy, cfg)

    late, on_time = coach(), coach()
    h = np.array([1])
    for f in feats[:4]:
        late.step(f, np.array([0]))
    late.step(feats[4], np.array([0]))
    late.step(feats[5], h, lag=2)  # given on frame 3, arrived at step 5
    for f in feats[:3]:
        on_time.step(f, np.array([0]))
    on_time.step(feats[3], h)
    np.testing.assert_allclose(late.policy.theta, on_time.policy.theta)
    assert np.any(late.policy.theta)


def test_keys_become_h_in_one_place():
    keys = KeyState({"left": (0, -1), "right": (0, 1), "up": (1, 1)}, 2)
    keys.down("left")
    keys.up("left")
    assert keys.h().tolist() == [-1, 0]  # a tap within the frame counts
    keys.new_frame()
    assert keys.h().tolist() == [0, 0]
    keys.down("left")
    keys.down("right", lag=3)
    keys.down("up")
    assert keys.h().tolist() == [0, 1] and keys.lag == 0  # opposite keys cancel


def test_a_task_file_env_is_taught_from_jpeg_frames(server_factory, tmp_path):
    from tests.server.conftest import STUDY

    pendulum = ROOT / "examples" / "pendulum" / "pendulum.toml"
    study = tmp_path / "study.toml"
    study.write_text(STUDY.format(participants=1, episodes=2, speed=4.0).replace(
        'name = "cartpole"', f'name = "{pendulum}"'))
    server = server_factory(study=study)
    p = SimulatedParticipant(server.url, server.tokens()[0], teacher="noisy",
                             task_files={"pendulum": str(pendulum)})
    p.consent()
    seen: list[dict] = []
    original = p._react

    async def spy(ws, msg, *args):  # noqa: ANN001, ANN002
        seen.append(msg)
        await original(ws, msg, *args)

    p._react = spy
    asyncio.run(p.teach())
    assert seen and seen[0]["image"].startswith("data:image/jpeg;base64,")
    file = next((server.root / "sessions").glob("*.db"))
    verify_session(file)
    assert len(read_session(file).episodes) == 2
