"""Session files: round trip, refusal of damaged or newer files, survival of kill -9."""

import json
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.store.sessions import SessionWriter, read_session
from soaprl.trajectory import Episode


def _episode(i, rng, length=50):
    return Episode(
        index=i,
        states=rng.normal(size=(length, 4)),
        actions=rng.uniform(-1, 1, size=(length, 1)),
        corrections=rng.integers(-1, 2, size=(length, 1)).astype(np.int8),
        baseline_return=float(length),
        terminated=True,
        preference=0 if i == 0 else 1,
    )


def _write(path, n=3):
    rng = np.random.default_rng(0)
    w = SessionWriter.create(path, {"task": "cartpole", "soap_alpha": 1.0, "w_init": [0.0, 0.0]})
    eps = [_episode(i, rng) for i in range(n)]
    for ep in eps:
        w.append(ep, np.arange(2.0) + ep.index, np.ones((1, 3)) * ep.index, np.zeros((1, 3)))
    w.close()
    return eps


def test_round_trip_is_exact(tmp_path):
    path = tmp_path / "s.db"
    eps = _write(path)
    s = read_session(path)
    assert s.task == "cartpole" and len(s.episodes) == 3
    for a, b in zip(eps, s.episodes, strict=True):
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.corrections, b.corrections)
        assert a.preference == b.preference
    np.testing.assert_array_equal(s.weights[-1], [2.0, 3.0])
    np.testing.assert_array_equal(s.policy_theta, np.full((1, 3), 2.0))
    assert s.config["schema_version"] == 3 and "soaprl_version" in s.config
    assert read_session(path).content_hash == s.content_hash


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "s.db"
    _write(path)
    with pytest.raises(SoaprlError):
        SessionWriter.create(path, {"task": "cartpole"})


def test_not_sqlite_and_truncated_files(tmp_path):
    bad = tmp_path / "bad.db"
    bad.write_text("hello")
    with pytest.raises(SoaprlError, match="not an SQLite"):
        read_session(bad)
    path = tmp_path / "s.db"
    _write(path)
    data = path.read_bytes()
    trunc = tmp_path / "trunc.db"
    trunc.write_bytes(data[: len(data) // 3])
    with pytest.raises(SoaprlError):
        read_session(trunc)
    with pytest.raises(SoaprlError):
        read_session(tmp_path / "missing.db")


def test_newer_schema_is_refused(tmp_path):
    path = tmp_path / "s.db"
    _write(path)
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (json.dumps(99),))
    with pytest.raises(SoaprlError, match="newer"):
        read_session(path)


def test_kill_9_mid_episode_keeps_finished_episodes(tmp_path):
    path = tmp_path / "killed.db"
    # A real teaching process with an oracle teacher; killed while an episode runs.
    proc = subprocess.Popen(
        [sys.executable, "-m", "soaprl", "teach", "cartpole", "--teacher", "oracle",
         "--session", str(path), "--max-episodes", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    seen = 0
    deadline = time.time() + 120
    while seen < 4 and time.time() < deadline:
        line = proc.stderr.readline()
        seen += line.startswith("episode")
    time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert seen >= 4
    s = read_session(path)
    assert len(s.episodes) >= seen
    for i, ep in enumerate(s.episodes):
        assert ep.index == i and ep.length == ep.states.shape[0] > 0
    assert not s.episodes[-1].green_light


def test_schema_1_files_without_checksums_are_still_read(tmp_path):
    # A session written before checksums (schema 1): the same tables less the two columns.
    path = tmp_path / "v1.db"
    conn = sqlite3.connect(path)
    conn.executescript("""
        CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
        CREATE TABLE episodes (idx INTEGER PRIMARY KEY, length INTEGER NOT NULL,
            baseline_return REAL NOT NULL, terminated INTEGER NOT NULL, preference INTEGER NOT NULL,
            green_light INTEGER NOT NULL, n_corrections INTEGER NOT NULL, extra TEXT NOT NULL,
            w TEXT NOT NULL, theta TEXT NOT NULL, psi TEXT NOT NULL, finished_at REAL NOT NULL);
        CREATE TABLE steps (episode INTEGER NOT NULL, t INTEGER NOT NULL, state TEXT NOT NULL,
            action TEXT NOT NULL, h TEXT NOT NULL, PRIMARY KEY (episode, t)) WITHOUT ROWID;
    """)
    meta = {"kind": "soaprl-session", "schema_version": 1, "task": "cartpole", "w_init": [0.0],
            "soap_alpha": 1.0, "state_size": 4, "action_dim": 1}
    conn.executemany("INSERT INTO meta VALUES (?, ?)", [(k, json.dumps(v)) for k, v in meta.items()])
    conn.executemany("INSERT INTO steps VALUES (0, ?, ?, '[0.5]', '[1]')",
                     [(t, json.dumps([0.0, 0.0, 0.01 * t, 0.0])) for t in range(3)])
    conn.execute("INSERT INTO episodes VALUES (0, 3, 3.0, 1, 0, 0, 3, '{}', '[0.0]', '[[1.0]]', "
                 "'[[0.0]]', 0.0)")
    conn.commit()
    conn.close()
    s = read_session(path)
    assert s.config["schema_version"] == 1 and len(s.episodes) == 1
    np.testing.assert_array_equal(s.episodes[0].states[:, 2], [0.0, 0.01, 0.02])
    from soaprl.store.sessions import verify_session

    assert verify_session(path) == {"ok": True, "episodes": 1, "checksums": False, "pending": None}
    # Without checksums a changed value is still checked for its type.
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE steps SET state = '[0.0, \"x\"]' WHERE t = 1")
    conn.close()
    with pytest.raises(SoaprlError, match="episode 0"):
        read_session(path)


def test_schema_2_sessions_read_and_continue_as_before(tmp_path, monkeypatch):
    """A schema 2 file (answers in the episode rows) reads with the same preferences and weights
    as the schema 3 file of the same run, and a resumed one is continued in its own format."""
    import sqlite3

    import soaprl.store.sessions as sessions
    from soaprl.store.sessions import verify_session
    from soaprl.teaching import TeachConfig, TeachingSession, teach

    config = TeachConfig(task="cartpole", teacher="noisy", seed=5, max_episodes=3)
    new = teach(config, tmp_path / "v3.db").session

    def by_hand(session, episodes):
        teacher = session.simulated_teacher()
        for _ in range(episodes):
            obs = session.begin_episode()
            teacher.start_episode(session.run.index, obs)
            while not session.step(teacher.correction(session.run.state, session.run.action)):
                pass
            ep = session.record_steps()
            pref = 0 if session.previous is None else teacher.preference(ep, session.previous)
            judged = session.end_episode(pref)
            session.commit(teacher.green_light([*session.episodes, judged]))

    with monkeypatch.context() as m:  # what an earlier soaprl wrote
        m.setattr(sessions, "SESSION_SCHEMA_VERSION", 2)
        m.setattr(sessions, "_SCHEMA", sessions._SCHEMA_V2)
        first = TeachingSession(config, tmp_path / "v2.db", simulated=True)
        by_hand(first, 2)
        first.close()
    old = read_session(tmp_path / "v2.db")
    assert old.config["schema_version"] == 2 and len(old.episodes) == 2
    resumed = TeachingSession(config, tmp_path / "v2.db", simulated=True, resume=True)
    assert not resumed.writer.records_answers
    by_hand(resumed, 1)
    resumed.close()
    old = read_session(tmp_path / "v2.db")
    with sqlite3.connect(tmp_path / "v2.db") as conn:
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    conn.close()
    assert old.config["schema_version"] == 2 and "answers" not in tables
    assert [e.preference for e in old.episodes] == [e.preference for e in new.episodes]
    assert [e.green_light for e in old.episodes] == [e.green_light for e in new.episodes]
    np.testing.assert_array_equal(np.array(old.weights[:2]), np.array(new.weights[:2]))
    verify_session(tmp_path / "v2.db")


@pytest.mark.parametrize("where", ["chmod", "link"])
def test_an_interrupt_while_the_session_file_is_created_leaves_no_temporary_file(
        tmp_path, monkeypatch, where):
    # A Ctrl-C landing inside create() (seen beside a CPU hog: the interrupt came while the
    # file was being built) must not leave ".s.db.creating" beside the session.
    import soaprl.store.sessions as sessions

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sessions.os, where, interrupt)
    path = tmp_path / "s.db"
    with pytest.raises(KeyboardInterrupt):
        SessionWriter.create(path, {"task": "cartpole"})
    assert sorted(p.name for p in tmp_path.iterdir()) == []
