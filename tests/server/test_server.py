"""The study server end to end over loopback: simulated participants, faults, isolation."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import urllib.request

import numpy as np
import pytest

from soaprl.server.client import SimulatedParticipant
from soaprl.store.sessions import read_session, verify_session
from tests.server.conftest import ADMIN, ROOT
from tests.server.conftest import STUDY as STUDY_TEXT


def _sessions(server):
    return sorted((server.root / "sessions").glob("*.db"))


def test_simulated_participants_teach_a_study_end_to_end(server_factory):
    server = server_factory(participants=2, episodes=3)
    tokens = server.tokens()
    assert len(tokens) == 2
    for i, token in enumerate(tokens):
        p = SimulatedParticipant(server.url, token, teacher="noisy", seed=i)
        p.consent()
        asyncio.run(p.teach())
        assert p.stats.episodes == 3 and not p.stats.errors
        assert p.questionnaire()["completion_code"] == "SOAP-4711"
    files = _sessions(server)
    assert len(files) == 2
    for f in files:
        verify_session(f)
        s = read_session(f)
        assert len(s.episodes) == 3 and s.episodes[-1].green_light
        assert s.config["study"]["name"] == "pilot"
        assert {s.config["study"]["condition"] for s in map(read_session, files)} == {"fast", "slow"}
    # Ordinary sessions: the command line verifies and exports them like any other.
    for argv in (["inspect", "--verify", str(files[0])],
                 ["export", str(files[0]), "--format", "minari", "--dataset-id", "soaprl/study-v0",
                  "--out", str(server.root.parent / "datasets")]):
        proc = subprocess.run([sys.executable, "-m", "soaprl", *argv], capture_output=True, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
        assert proc.returncode == 0, proc.stderr
    req = urllib.request.Request(server.url + "/admin/api/progress",
                                 headers={"authorization": f"Bearer {ADMIN}"})
    rows = json.loads(urllib.request.urlopen(req).read())["participants"]
    assert [r["progress"]["cartpole"]["episodes"] for r in rows] == [3, 3]
    import io
    import zipfile

    auth = {"authorization": f"Bearer {ADMIN}"}
    zipped = urllib.request.urlopen(urllib.request.Request(
        server.url + "/admin/download/sessions.zip", headers=auth)).read()
    names = zipfile.ZipFile(io.BytesIO(zipped)).namelist()
    assert sorted(names) == sorted(f.name for f in files)
    csv = urllib.request.urlopen(urllib.request.Request(
        server.url + "/admin/download/answers.csv", headers=auth)).read()
    assert b"tlx_mental" in csv and b"comments" in csv
    for path in ("/admin", "/admin/api/progress", "/admin/download/answers.csv",
                 "/admin/download/sessions.zip", f"/admin?token={tokens[0]}"):
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(server.url + path)
        assert err.value.code == 403


def _replay(server_session, path):
    """The server session's key events given to the teaching code directly (no socket)."""
    from soaprl.teachers.keys import KeyState
    from soaprl.teaching import TeachConfig, TeachingSession

    config = server_session.config["config"]
    direct = TeachingSession(TeachConfig.from_dict(config), path, simulated=False)
    for ep in server_session.episodes:
        direct.begin_episode()
        keys = KeyState({"left": (0, -1), "right": (0, 1)}, 1)
        events = ep.extra["keys"]
        while True:
            for step, frame, kind, action, _ms in events:
                if step == direct.run.t:
                    (keys.down if kind == "down" else keys.up)(action, step - frame)
            if direct.step(keys.h(), keys.lag):
                break
            keys.new_frame()
        direct.end_episode(ep.preference)
        direct.commit(ep.green_light)
    return direct.finish()


@pytest.mark.parametrize("latency", [0.0, 0.012])
def test_the_same_key_timeline_through_the_socket_and_directly_gives_the_same_session(
        server_factory, tmp_path, latency):
    server = server_factory(participants=1, episodes=3)
    timeline = [(0, 2, "down", "right"), (0, 6, "up", "right"), (0, 8, "down", "left"),
                (0, 12, "up", "left"), (1, 1, "down", "left"), (1, 5, "up", "left"),
                (2, 3, "down", "right"), (2, 9, "up", "right")]
    p = SimulatedParticipant(server.url, server.tokens()[0], teacher="noisy", timeline=timeline,
                             latency=latency)
    p.consent()
    asyncio.run(p.teach())
    assert not p.stats.errors
    served = read_session(_sessions(server)[0])
    logged = [(ep.index, *e) for ep in served.episodes for e in ep.extra["keys"]]
    sent = sorted((i, frame, kind, key) for i, _step, frame, kind, key, _ms in logged)
    if latency == 0:
        assert sent == sorted(timeline)  # every key event credited to the frame it was given on
    else:
        # A late key is still credited to the frame it was given on (those that arrived
        # before their episode ended), and it did arrive late.
        assert sent and set(sent) <= set(timeline)
        assert max(step - frame for _i, step, frame, *_ in logged) >= 1
    direct = _replay(served, tmp_path / "direct.db").session
    assert len(direct.episodes) == 3
    for a, b in zip(served.episodes, direct.episodes, strict=True):
        np.testing.assert_array_equal(a.corrections, b.corrections)
        np.testing.assert_array_equal(a.states, b.states)
        assert a.preference == b.preference
    np.testing.assert_array_equal(served.weights, direct.weights)
    np.testing.assert_array_equal(served.policy_theta, direct.policy_theta)
    assert served.episodes[0].n_corrections > 0


async def _raw(url, token, script):
    import websockets

    async with websockets.connect(url.replace("http://", "ws://") + f"/ws/{token}") as ws:
        return await script(ws)


def test_bad_messages_get_a_clean_error_and_tokens_are_isolated(server_factory):
    import websockets

    server = server_factory(participants=2, episodes=2)
    a, b = server.tokens()
    SimulatedParticipant(server.url, a).consent()

    async def script(ws):
        errors = []

        async def until(kind):
            while True:
                m = json.loads(await ws.recv())
                if m["type"] == "error":
                    errors.append(m)
                if m["type"] == kind:
                    return m

        await until("ready")
        await ws.send(json.dumps({"type": "key", "kind": "down", "key": "left", "frame": 0,
                                  "episode": 0}))  # before start: no episode runs
        for bad in ("not json", json.dumps({"type": 5}), "x" * 5000, json.dumps({"type": "what"}),
                    "[" * 500 + "]" * 500):
            await ws.send(bad)
        await ws.send(json.dumps({"type": "start"}))
        frame = await until("frame")
        await ws.send(json.dumps({"type": "pause"}))  # the frame on show stays: ids are stable
        await until("paused")
        fid = frame["id"]
        for key in ({"kind": "down", "key": "left", "frame": 10**6, "episode": 0},
                    {"kind": "down", "key": "left", "frame": -1, "episode": 0},
                    {"kind": "down", "key": "left", "episode": 0},
                    {"kind": "down", "key": "left", "frame": fid},
                    {"kind": "down", "key": "left", "frame": fid, "episode": 7},
                    {"kind": "down", "key": "nosuchkey", "frame": fid, "episode": 0},
                    {"kind": "sideways", "key": "left", "frame": fid, "episode": 0}):
            await ws.send(json.dumps({"type": "key", **key}))
        while len(errors) < 13:
            m = json.loads(await ws.recv())
            if m["type"] == "error":
                errors.append(m)
        return errors

    errors = asyncio.run(_raw(server.url, a, script))
    assert len(errors) == 13 and all(e["fatal"] is False for e in errors)
    words = [e["message"] for e in errors]
    assert not any("Traceback" in w or str(server.root.parent) in w or str(ROOT) in w for w in words)
    assert "no episode is running" in words[0]
    assert "not JSON" in words[1] and "too long" in words[3] and "JSON object" in words[5]
    assert "out of order" in words[6] and "out of order" in words[7]
    assert '"frame"' in words[8] and '"episode"' in words[9] and "episode 7" in words[10]
    assert "unknown key name" in words[11] or "nosuchkey" in words[11]
    assert "down/up" in words[12]
    # Nothing of a dropped episode is kept; the participant continues where they were.
    p = SimulatedParticipant(server.url, a, teacher="noisy")
    asyncio.run(p.teach())
    assert p.stats.episodes == 2
    files = _sessions(server)
    assert len(files) == 1  # b's session does not exist: a wrote only their own
    assert read_session(files[0]).config["study"]["participant"] != __import__(
        "soaprl.server.store", fromlist=["token_hash"]).token_hash(b)
    # A made-up token reads and writes nothing; b has not consented, so b's socket is refused.
    for token in ("made-up", b):
        async def first(ws):
            return json.loads(await ws.recv())

        refused = asyncio.run(_raw(server.url, token, first))
        assert refused["type"] == "error" and refused["fatal"] is True
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(server.url + "/api/p/made-up")
    assert err.value.code == 404
    with pytest.raises(urllib.error.HTTPError) as err:  # b's questionnaire is not open to a's data
        urllib.request.urlopen(urllib.request.Request(
            server.url + f"/api/p/{b}/questionnaire", data=b"{}", method="POST"))
    assert err.value.code == 409
    assert websockets  # imported for the client


def test_kill_9_mid_episode_keeps_every_committed_episode_and_the_participant_continues(
        server_factory):
    import time

    server = server_factory(participants=1, episodes=4, speed=2.0)
    token = server.tokens()[0]
    p = SimulatedParticipant(server.url, token, teacher="noisy")
    p.consent()
    path = server.root / "sessions"

    async def teach_until_killed():
        task = asyncio.create_task(p.teach())
        while True:
            await asyncio.sleep(0.05)
            files = list(path.glob("*.db"))
            if files and p.stats.episodes >= 2 and p.stats.frames > 0:
                break
        await asyncio.sleep(0.1)
        server.kill()
        try:
            await task
        except Exception:  # noqa: BLE001 (the connection dropped, as intended)
            pass

    asyncio.run(teach_until_killed())
    file = list(path.glob("*.db"))[0]
    verify_session(file)
    kept = len(read_session(file).episodes)
    assert kept >= 2
    server.start()
    t0 = time.time()
    q = SimulatedParticipant(server.url, token, teacher="noisy", seed=1)
    asyncio.run(q.teach())
    assert time.time() - t0 < 60
    verify_session(file)
    s = read_session(file)
    assert len(s.episodes) == 4 and s.episodes[-1].green_light
    assert [e.index for e in s.episodes] == [0, 1, 2, 3]


def test_postgresql_store_serves_two_processes_and_exports_the_sessions(server_factory, postgres_url,
                                                                        tmp_path):
    import subprocess
    import sys

    from tests.server.conftest import ROOT, Server, write_study

    study = write_study(tmp_path, participants=1, episodes=3)
    first = server_factory(study=study, db=postgres_url)
    token = first.tokens()[0]
    p = SimulatedParticipant(first.url, token, teacher="noisy", max_episodes=3)
    p.consent()

    async def two_episodes_then_kill():
        task = asyncio.create_task(p.teach())
        while p.stats.episodes < 2:
            await asyncio.sleep(0.02)
        first.kill()
        try:
            await task
        except Exception:  # noqa: BLE001 (the connection dropped, as intended)
            pass

    asyncio.run(two_episodes_then_kill())
    # Another process with an empty working folder (another host) continues from PostgreSQL.
    second = Server(study, tmp_path / "other-host", postgres_url).start()
    try:
        q = SimulatedParticipant(second.url, token, teacher="noisy", seed=1)
        asyncio.run(q.teach())
        assert q.stats.episodes >= 1
    finally:
        second.stop()
    out = tmp_path / "export"
    done = subprocess.run([sys.executable, "-m", "soaprl", "study", "export", str(study), "--db",
                           postgres_url, "-o", str(out), "--root", str(tmp_path / "x")],
                          capture_output=True, text=True, env={**__import__("os").environ,
                                                               "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 0, done.stderr
    files = sorted(out.glob("*.db"))
    assert len(files) == 1
    verify_session(files[0])
    s = read_session(files[0])
    assert len(s.episodes) == 3 and s.episodes[-1].green_light
    assert (out / "answers.csv").read_text().startswith("participant,")


def _progress(server):
    req = urllib.request.Request(server.url + "/admin/api/progress",
                                 headers={"authorization": f"Bearer {ADMIN}"})
    return json.loads(urllib.request.urlopen(req).read())


def test_fifty_back_to_back_connections_leave_one_live_and_no_lock(server_factory):
    import websockets

    server = server_factory(participants=1, episodes=2)
    token = server.tokens()[0]
    p = SimulatedParticipant(server.url, token, teacher="noisy")
    p.consent()
    url = server.url.replace("http://", "ws://") + f"/ws/{token}"

    async def storm():
        conns = [await websockets.connect(url) for _ in range(50)]
        told, codes = [], []
        for ws in conns[:-1]:
            seen = []
            try:
                while True:
                    seen.append(json.loads(await asyncio.wait_for(ws.recv(), 60))["type"])
            except websockets.ConnectionClosed:
                pass
            told.append(seen[-1] if seen else None)
            codes.append(ws.close_code)
        last = conns[-1]
        first = []
        while "ready" not in first:
            first.append(json.loads(await asyncio.wait_for(last.recv(), 60))["type"])
        online = [r["connected"] for r in _progress(server)["participants"]]
        for ws in conns:
            await ws.close()
        return told, codes, first, online

    told, codes, first, online = asyncio.run(storm())
    assert told == ["taken_over"] * 49 and codes == [4001] * 49
    assert first == ["task", "ready"] and online == [True]
    # No orphaned session holds the lock: the participant teaches on to the questionnaire.
    asyncio.run(p.teach())
    assert p.stats.episodes == 2 and not p.stats.errors and not p.stats.taken_over
    assert p.questionnaire()["completion_code"] == "SOAP-4711"
    (file,) = _sessions(server)
    verify_session(file)
    assert len(read_session(file).episodes) == 2


def test_a_new_tab_takes_over_and_the_old_one_is_told(server_factory):
    import websockets

    server = server_factory(participants=1, episodes=3, speed=1.0)
    token = server.tokens()[0]
    SimulatedParticipant(server.url, token).consent()
    url = server.url.replace("http://", "ws://") + f"/ws/{token}"

    async def two_tabs():
        old = await websockets.connect(url)
        while json.loads(await old.recv())["type"] != "ready":
            pass
        await old.send(json.dumps({"type": "start"}))
        while json.loads(await old.recv())["type"] != "frame":
            pass
        new = await websockets.connect(url)  # mid-episode, as a second tab would
        last = None
        try:
            while True:
                last = json.loads(await asyncio.wait_for(old.recv(), 30))
        except websockets.ConnectionClosed:
            pass
        got = [json.loads(await asyncio.wait_for(new.recv(), 30))["type"] for _ in range(2)]
        await new.close()
        return last, old.close_code, got

    last, code, got = asyncio.run(two_tabs())
    assert last == {"type": "taken_over", "message": "This study is open in another tab or window."}
    assert code == 4001 and got == ["task", "ready"]


def test_closing_the_tab_at_the_preference_keeps_the_episode_and_the_prompt_comes_back(
        server_factory):
    import websockets

    server = server_factory(participants=1, episodes=3)
    token = server.tokens()[0]
    p = SimulatedParticipant(server.url, token, teacher="noisy")
    p.consent()
    asyncio.run(p.teach(leave_at="preference"))  # episode 0, then episode 1 up to its question
    assert p.stats.prompts == [("green_light", 0), ("preference", 1)] and p.stats.episodes == 2
    (file,) = _sessions(server)
    session = read_session(file)
    assert [e.index for e in session.episodes] == [0]
    assert session.pending is not None and session.pending.index == 1 and session.pending.length > 0
    assert verify_session(file)["pending"] == 1

    async def first_messages():
        async with websockets.connect(server.url.replace("http://", "ws://") + f"/ws/{token}") as ws:
            return [json.loads(await asyncio.wait_for(ws.recv(), 30)) for _ in range(2)]

    task, prompt = asyncio.run(first_messages())
    assert task["type"] == "task" and task["episodes_done"] == 2 and task["title"] == "Cart-pole"
    assert prompt["type"] == "prompt" and prompt["kind"] == "preference" and prompt["episode"] == 1
    assert prompt["number"] == 2 and prompt["outcome_text"].startswith(("The pole fell", "Balanced"))
    q = SimulatedParticipant(server.url, token, teacher="noisy", seed=1)
    asyncio.run(q.teach())
    assert q.stats.prompts[0] == ("preference", 1) and not q.stats.errors
    done = read_session(file)
    assert done.pending is None and [e.index for e in done.episodes] == [0, 1, 2]
    np.testing.assert_array_equal(done.episodes[1].states, session.pending.states)
    assert done.episodes[-1].green_light


def test_postgresql_refuses_a_stale_writer_and_never_loses_a_committed_episode(
        server_factory, postgres_url, tmp_path):
    import psycopg
    import websockets

    from tests.server.conftest import Server, write_study

    study = write_study(tmp_path, participants=1, episodes=4)
    # A database of its own (the PostgreSQL server is shared by the session's tests).
    with psycopg.connect(postgres_url, autocommit=True) as conn:
        conn.execute("DROP DATABASE IF EXISTS stale_writer")
        conn.execute("CREATE DATABASE stale_writer")
    postgres_url = postgres_url.rsplit("/", 1)[0] + "/stale_writer"
    a = server_factory(study=study, db=postgres_url)
    b = Server(study, tmp_path / "host-b", postgres_url).start()
    token = a.tokens()[0]
    SimulatedParticipant(a.url, token).consent()

    async def until(ws, kind):
        while True:
            m = json.loads(await asyncio.wait_for(ws.recv(), 60))
            if m["type"] == kind:
                return m

    async def scenario():
        stale = await websockets.connect(a.url.replace("http://", "ws://") + f"/ws/{token}")
        await until(stale, "ready")
        await stale.send(json.dumps({"type": "start"}))
        await until(stale, "committed")  # episode 0, taught on A
        await until(stale, "prompt")
        await stale.send(json.dumps({"type": "green_light", "value": "continue"}))
        await until(stale, "answer_saved")
        await until(stale, "ready")
        await stale.send(json.dumps({"type": "start"}))
        await until(stale, "frame")
        await stale.send(json.dumps({"type": "pause"}))  # A's connection stays open, mid-episode
        await until(stale, "paused")
        # The participant's next connection lands on B, which teaches episodes 1-3 to the end.
        q = SimulatedParticipant(b.url, token, teacher="noisy", seed=1, max_episodes=4)
        await q.teach()
        assert q.stats.episodes == 3 and not q.stats.errors
        # A's stale connection finishes its own "episode 1": refused, the connection ends.
        await stale.send(json.dumps({"type": "pause"}))
        fatal = await until(stale, "error")
        try:
            await asyncio.wait_for(stale.recv(), 30)
        except websockets.ConnectionClosed:
            pass
        return fatal, stale.close_code

    try:
        fatal, code = asyncio.run(scenario())
    finally:
        b.stop()
    assert fatal["fatal"] is True and "continued in another window or on another server" in fatal["message"]
    assert code == 1011
    out = tmp_path / "export"
    done = subprocess.run([sys.executable, "-m", "soaprl", "study", "export", str(study), "--db",
                           postgres_url, "-o", str(out), "--root", str(tmp_path / "x")],
                          capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 0, done.stderr
    (file,) = sorted(out.glob("*.db"))
    verify_session(file)
    s = read_session(file)
    # B's episodes 1-3 are all there: A's stale commit replaced nothing.
    assert [e.index for e in s.episodes] == [0, 1, 2, 3] and s.episodes[-1].green_light
    local_b = read_session(next((tmp_path / "host-b" / "sessions").glob("*.db")))
    for x, y in zip(s.episodes, local_b.episodes, strict=True):
        np.testing.assert_array_equal(x.states, y.states)


def test_a_cpu_hog_beside_the_server_is_recorded_and_flagged_in_session_dashboard_and_export(
        tmp_path):
    import csv

    from tests.server.conftest import Server, write_study

    study = write_study(tmp_path, participants=1, episodes=2, speed=4.0)  # 200 frames a second
    # The server yields to the hog (niceness 10): a spinner per core takes the CPU it needs.
    server = Server(study, tmp_path / "root", nice=10).start()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() or 2)]
    try:
        p = SimulatedParticipant(server.url, server.tokens()[0], teacher="noisy", timeline=[])
        p.consent()
        asyncio.run(p.teach())
        rows = _progress(server)["participants"]
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
        server.stop()
    assert p.stats.episodes == 2 and not p.stats.errors
    (file,) = _sessions(server)
    session = read_session(file)
    paces = [e.extra["pace"] for e in session.episodes]
    assert all(x["intended_hz"] == 200.0 and x["frames"] == e.length
               for x, e in zip(paces, session.episodes, strict=True))
    slow = [e.index for e in session.episodes if e.extra["pace"]["below_pace"]]
    assert slow and all(session.episodes[i].extra["pace"]["achieved_hz"] < 180 for i in slow)
    assert any(m["lagging"] for m in p.stats.pace)  # the page was told while it lagged
    assert rows[0]["progress"]["cartpole"]["below_pace"] == slow  # the dashboard's flag
    out = tmp_path / "export"
    done = subprocess.run([sys.executable, "-m", "soaprl", "study", "export", str(study), "--root",
                           str(tmp_path / "root"), "-o", str(out), "--json"],
                          capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["below_pace"] == {file.name: slow}
    table = list(csv.DictReader((out / "episodes.csv").open()))
    assert [int(r["episode"]) for r in table if r["below_pace"] == "True"] == slow


def test_a_key_flood_while_paused_is_bounded_in_what_is_stored(server_factory):
    import websockets

    server = server_factory(participants=1, episodes=2)
    token = server.tokens()[0]
    SimulatedParticipant(server.url, token).consent()

    async def flood():
        async with websockets.connect(server.url.replace("http://", "ws://") + f"/ws/{token}") as ws:
            async def until(kind):
                while True:
                    m = json.loads(await asyncio.wait_for(ws.recv(), 60))
                    if m["type"] == kind:
                        return m

            await until("ready")
            await ws.send(json.dumps({"type": "start"}))
            frame = await until("frame")
            await ws.send(json.dumps({"type": "pause"}))
            await until("paused")
            for i in range(30_000):
                await ws.send(json.dumps({"type": "key", "kind": "down" if i % 2 == 0 else "up",
                                          "key": "left", "frame": frame["id"], "episode": 0}))
            await asyncio.sleep(1.1)  # the bucket refills: the pause gets through
            await ws.send(json.dumps({"type": "pause"}))
            await until("committed")
            await until("prompt")

    asyncio.run(flood())
    (file,) = _sessions(server)
    episode = read_session(file).pending
    assert episode is not None and episode.index == 0
    assert 0 < len(episode.extra["keys"]) <= 8  # of 30,000: at most MAX_KEYS_PER_FRAME on one frame
    assert file.stat().st_size < 200_000


def test_a_server_error_reaches_the_page_without_a_path_and_the_log_has_it(server_factory):
    from soaprl.server.store import participant_id, token_hash

    server = server_factory(participants=1, episodes=2)
    token = server.tokens()[0]
    SimulatedParticipant(server.url, token).consent()
    broken = server.root / "sessions" / f"{participant_id(token_hash(token))}-cartpole.db"
    broken.parent.mkdir(parents=True, exist_ok=True)
    broken.write_bytes(b"not a session at all" * 10)

    async def first(ws):
        return json.loads(await asyncio.wait_for(ws.recv(), 30))

    msg = asyncio.run(_raw(server.url, token, first))
    assert msg["type"] == "error" and msg["fatal"] is True
    assert str(server.root) not in msg["message"] and "sessions" not in msg["message"]
    assert "reload the page" in msg["message"].lower()
    assert str(broken) in server.log_text()  # the researcher sees what went wrong


def test_a_study_task_taught_by_d_coach_in_the_browser_path(server_factory, tmp_path):
    """A [[task]] with policy = "mlp": participants teach a neural policy over the socket; the
    session records it and reads back, and a reward is learned from it."""
    pytest.importorskip("torch")
    from soaprl.neural import MLPArch, MLPPolicy

    study = tmp_path / "study.toml"
    study.write_text(STUDY_TEXT.format(participants=1, episodes=3, speed=4.0).replace(
        "episodes = 3", 'episodes = 3\npolicy = "mlp"\nneural = { hidden = [16, 16], '
        "error_magnitude = 0.5 }", 1))
    server = server_factory(study)
    p = SimulatedParticipant(server.url, server.tokens()[0], teacher="noisy")
    p.consent()
    asyncio.run(p.teach())
    assert p.stats.episodes == 3 and not p.stats.errors
    (path,) = _sessions(server)
    verify_session(path)
    s = read_session(path)
    arch = MLPArch.from_dict(s.config["policy_arch"])
    assert arch.hidden == (16, 16) and s.config["config"]["policy"] == "mlp"
    assert s.config["coach_resolved"]["learner"] == "d-coach"
    assert s.config["coach_resolved"]["error_magnitude"] == 0.5
    taught = MLPPolicy(arch, s.policy_theta)
    assert s.policy_theta.size == arch.n_params
    # The corrections moved the network away from its seeded start.
    fresh = MLPPolicy(arch, seed=0)
    states = np.concatenate([e.states for e in s.episodes])
    assert int(np.concatenate([e.corrections for e in s.episodes]).any(axis=-1).sum()) > 0
    assert not np.allclose(np.stack([taught.predict(x) for x in states[:50]]),
                           np.stack([fresh.predict(x) for x in states[:50]]))
    import soaprl

    assert soaprl.learn_reward(s, method="bt").w.shape[0] > 0
