"""The study server's HTTP side: headers, Origin, admin cookie, bodies, consent, CSV, recruitment."""

from __future__ import annotations

import asyncio
import csv
import http.client
import io
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from soaprl.errors import SoaprlError
from soaprl.server.client import SimulatedParticipant
from soaprl.server.store import StudyStore, csv_cell, participant_id, token_hash
from soaprl.server.study import load_study
from soaprl.store.sessions import read_session
from tests.server.conftest import ADMIN, ROOT, STUDY, write_study

PUBLIC = "https://study.example.org"


def _request(server, method, path, body=None, headers=None):
    """(status, headers, body bytes) without following redirects."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    try:
        conn.request(method, path, body=body, headers=headers or {})
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


def _post(server, path, obj, origin=None):
    headers = {"content-type": "application/json"}
    if origin:
        headers["origin"] = origin
    return _request(server, "POST", path, json.dumps(obj).encode(), headers)


def test_pages_carry_security_headers_and_no_inline_script(server_factory):
    server = server_factory(participants=1, episodes=1, args=["--public-url", PUBLIC])
    token = server.tokens()[0]
    status, headers, body = _request(server, "GET", f"/p/{token}")
    assert status == 200
    csp = headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp
    assert headers["x-frame-options"] == "DENY" and headers["referrer-policy"] == "no-referrer"
    assert headers["cache-control"] == "no-store" and headers["x-content-type-options"] == "nosniff"
    html = body.decode()
    # Every script is a file; no inline script, handler attribute or style attribute.
    assert re.findall(r"<script\b[^>]*>", html) == ['<script src="/static/participant.js" defer>']
    assert not re.search(r"\son\w+\s*=", html) and " style=" not in html
    for name, kind in (("participant.js", "javascript"), ("admin.js", "javascript"),
                       ("style.css", "text/css"), ("admin.html", "text/html")):
        status, headers, _ = _request(server, "GET", f"/static/{name}")
        assert status == 200 and kind in headers["content-type"]
        assert "default-src 'none'" in headers["content-security-policy"]
    for bad in ("/static/page.py", "/static/..%2fpage.py", "/static/nothing.js"):
        assert _request(server, "GET", bad)[0] == 404
    status, headers, body = _request(server, "GET", f"/api/p/{token}")
    assert status == 200 and headers["cache-control"] == "no-store"
    info = json.loads(body)
    assert info["phase"] == "consent" and "condition" not in info
    assert info["keys"]["better"] == ["B"] and info["keys"]["continue"][0] == "Enter"
    # Nothing a participant sees names the server's folders.
    for path in (f"/p/{token}", f"/api/p/{token}", "/p/no-such-token", "/api/p/no-such-token"):
        assert str(server.root) not in _request(server, "GET", path)[2].decode()
    # The links use the public URL.
    assert (server.root / "links.txt").read_text().startswith(f"{PUBLIC}/p/")


def test_posts_and_socket_upgrades_from_another_origin_are_refused(server_factory):
    import websockets
    import websockets.exceptions

    server = server_factory(participants=2, episodes=1, args=["--public-url", PUBLIC])
    a, b = server.tokens()
    status, _, body = _post(server, f"/api/p/{a}/consent", {"consent": True}, "http://evil.example")
    assert status == 403 and b"another site" in body
    assert json.loads(_request(server, "GET", f"/api/p/{a}")[2])["phase"] == "consent"  # not recorded
    assert _post(server, f"/api/p/{a}/consent", {"consent": True}, server.url)[0] == 200
    assert _post(server, f"/api/p/{b}/consent", {"consent": True}, PUBLIC)[0] == 200
    ws_url = server.url.replace("http://", "ws://") + f"/ws/{a}"

    async def first_message(origin):
        async with websockets.connect(ws_url, origin=origin) as ws:
            return json.loads(await asyncio.wait_for(ws.recv(), 30))

    with pytest.raises(websockets.exceptions.InvalidStatus) as err:
        asyncio.run(first_message("http://evil.example"))
    assert err.value.response.status_code == 403
    assert asyncio.run(first_message(server.url))["type"] in ("task", "ready", "prompt")


def test_the_admin_token_moves_from_the_url_into_an_httponly_cookie(server_factory):
    server = server_factory(participants=1, episodes=1)
    status, headers, _ = _request(server, "GET", f"/admin?token={ADMIN}")
    assert status == 303 and headers["location"] == "/admin"
    cookie = headers["set-cookie"]
    assert cookie.startswith(f"soaprl_admin={ADMIN};")
    assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
    assert "Path=/admin" in cookie
    jar = {"cookie": f"soaprl_admin={ADMIN}"}
    status, headers, body = _request(server, "GET", "/admin", headers=jar)
    assert status == 200 and b"admin.js" in body and headers["cache-control"] == "no-store"
    status, headers, body = _request(server, "GET", "/admin/api/progress", headers=jar)
    assert status == 200 and headers["cache-control"] == "no-store"
    assert len(json.loads(body)["participants"][0]["participant"]) == 16
    assert _request(server, "GET", "/admin/download/answers.csv", headers=jar)[0] == 200
    # The token in the URL no longer opens anything but the redirect; a wrong one nothing.
    assert _request(server, "GET", f"/admin/api/progress?token={ADMIN}")[0] == 403
    assert _request(server, "GET", f"/admin/download/sessions.zip?token={ADMIN}")[0] == 403
    assert _request(server, "GET", "/admin?token=wrong")[0] == 403
    assert _request(server, "GET", "/admin", headers={"cookie": "soaprl_admin=wrong"})[0] == 403
    assert _request(server, "GET", "/admin/api/progress",
                    headers={"authorization": f"Bearer {ADMIN}"})[0] == 200


def test_a_declined_consent_is_recorded_and_the_participant_cannot_teach(server_factory):
    server = server_factory(participants=2, episodes=1)
    a, b = server.tokens()
    assert _post(server, f"/api/p/{a}/consent", {"consent": False})[0] == 200
    assert json.loads(_request(server, "GET", f"/api/p/{a}")[2])["phase"] == "declined"
    status, _, body = _post(server, f"/api/p/{a}/consent", {"consent": True})
    assert status == 409 and b"declined" in body
    assert _post(server, f"/api/p/{a}/consent", {"consent": "maybe"})[0] == 400

    async def first(ws_url):
        import websockets

        async with websockets.connect(ws_url) as ws:
            return json.loads(await asyncio.wait_for(ws.recv(), 30))

    assert asyncio.run(first(server.url.replace("http://", "ws://") + f"/ws/{a}"))["type"] == "error"
    rows = json.loads(_request(server, "GET", "/admin/api/progress",
                               headers={"authorization": f"Bearer {ADMIN}"})[2])["participants"]
    assert [r["declined"] for r in rows] == [True, False]
    assert not any(r["consented"] for r in rows)
    # The older form of yes still works (the simulated participants send it).
    assert _post(server, f"/api/p/{b}/consent", {"agree": True})[0] == 200
    assert json.loads(_request(server, "GET", f"/api/p/{b}")[2])["phase"] == "teach"


def test_bad_bodies_get_400_or_413_never_500(server_factory):
    server = server_factory(participants=1, episodes=1)
    token = server.tokens()[0]
    path = f"/api/p/{token}/consent"
    deep = b"[" * 30000 + b"]" * 30000  # under the 64 KB limit, too deep to parse
    deep_obj = b'{"a":' * 10000 + b"1" + b"}" * 10000
    for body in (deep, deep_obj, b"not json", b"\xff\xfe", b'{"consent": 1' + b"9" * 5000 + b"}"):
        status, _, out = _request(server, "POST", path, body, {"content-type": "application/json"})
        assert status == 400, (body[:20], status)
        assert "Traceback" not in out.decode() and "error" in json.loads(out)
    # Over 64 KB: refused while it is read, declared (Content-Length) or not (chunked).
    big = b'{"consent": true, "pad": "' + b"x" * 70000 + b'"}'
    assert _request(server, "POST", path, big, {"content-type": "application/json"})[0] == 413
    chunks = iter([big[i:i + 8192] for i in range(0, len(big), 8192)])
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
    conn.request("POST", path, body=chunks, headers={"content-type": "application/json"},
                 encode_chunked=True)
    assert conn.getresponse().status == 413
    conn.close()
    assert json.loads(_request(server, "GET", f"/api/p/{token}")[2])["phase"] == "consent"
    # The questionnaire route too, once the participant is there.
    SimulatedParticipant(server.url, token).consent()
    asyncio.run(SimulatedParticipant(server.url, token, teacher="noisy").teach())
    for body in (deep, deep_obj, b"[]"):
        status, _, out = _request(server, "POST", f"/api/p/{token}/questionnaire", body,
                                  {"content-type": "application/json"})
        assert status == 400 and "Traceback" not in out.decode()
    assert server.proc.poll() is None and "Traceback" not in server.log_text()


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


def _send_huge(port: int, path: str, total: int, chunked: bool) -> tuple[bytes, int]:
    """POST ``total`` bytes of body; (what the server answered, bytes it took)."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    head = f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
    head += "Transfer-Encoding: chunked\r\n\r\n" if chunked else f"Content-Length: {total}\r\n\r\n"
    answer = bytearray()

    def read() -> None:
        try:
            while chunk := sock.recv(65536):
                answer.extend(chunk)
        except OSError:
            pass

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    sent = 0
    block = b"x" * (1 << 20)
    try:
        sock.sendall(head.encode())
        while sent < total:
            data = (f"{len(block):x}\r\n".encode() + block + b"\r\n") if chunked else block
            sock.sendall(data)
            sent += len(block)
        if chunked:
            sock.sendall(b"0\r\n\r\n")
    except OSError:
        pass  # the server closed the connection: it would not take the rest
    reader.join(30)
    sock.close()
    return bytes(answer), sent


def test_a_300_mb_body_is_refused_without_the_server_growing(server_factory):
    server = server_factory(participants=1, episodes=1)
    token = server.tokens()[0]
    _request(server, "GET", f"/api/p/{token}")  # warm the routes up before measuring
    before = _rss_kb(server.proc.pid)
    for chunked in (False, True):
        answer, sent = _send_huge(server.port, f"/api/p/{token}/consent", 300 << 20, chunked)
        grown = _rss_kb(server.proc.pid) - before
        assert grown < 10 * 1024, f"server grew by {grown} KB (chunked={chunked})"
        assert answer.startswith(b"HTTP/1.1 413"), (chunked, answer[:80], sent)
        assert sent < 100 << 20  # the connection closed early: the rest was not waited for
    assert server.proc.poll() is None
    assert json.loads(_request(server, "GET", f"/api/p/{token}")[2])["phase"] == "consent"


def test_answers_csv_neutralises_formula_cells(tmp_path):
    store = StudyStore(str(tmp_path / "study.db"), "pilot")
    token = "tok-" + "a" * 20
    store.add_participant(token, "=cond()", ["cartpole"])
    hostile = {"a": "=HYPERLINK(\"http://x\",\"y\")", "b": "+1", "c": "-2", "d": "@SUM(A1)",
               "e": "\tx", "f": "\rx", "g": "plain = text", "h": "7"}
    store.save_answers(token_hash(token), hostile, time.time())
    rows = list(csv.DictReader(io.StringIO(store.answers_csv())))
    got = {r["item"]: r["answer"] for r in rows}
    assert got == {k: ("'" + v if k in "abcdef" else v) for k, v in hostile.items()}
    assert {r["condition"] for r in rows} == {"'=cond()"}
    assert {r["participant"] for r in rows} == {participant_id(token_hash(token))}
    assert all(len(r["participant"]) == 16 for r in rows)
    assert csv_cell(5) == 5 and csv_cell("-") == "'-"
    store.close()


RECRUITING = STUDY + """
[recruitment]
id_param = ["PROLIFIC_PID", "workerId"]
completion_url = "https://app.prolific.com/submissions/complete?cc=C1234"
"""


@pytest.mark.parametrize("table, words", [
    ('id_param = "PROLIFIC_PID"\ntypo = 1\n', "unknown key 'typo'"),
    ('id_param = ""\n', "id_param must be"),
    ('id_param = ["a b"]\n', "id_param must be"),
    ("id_param = 5\n", "id_param must be"),
    ('completion_url = "https://x"\n', "id_param must be"),
    ('id_param = "PID"\ncompletion_url = "javascript:alert(1)"\n', "completion_url must be"),
    ('id_param = "PID"\ncompletion_url = "https://x/\\nq"\n', "completion_url must be"),
])
def test_a_bad_recruitment_table_is_refused_in_one_line(tmp_path, table, words):
    path = tmp_path / "study.toml"
    path.write_text(STUDY.format(participants=2, episodes=3, speed=4.0) + "[recruitment]\n" + table)
    with pytest.raises(SoaprlError, match=words) as err:
        load_study(path)
    assert "\n" not in str(err.value).strip()


def test_a_panel_id_gets_one_link_slot_and_the_completion_redirect(server_factory, tmp_path):
    path = tmp_path / "study.toml"
    path.write_text(RECRUITING.format(participants=2, episodes=1, speed=4.0))
    assert load_study(path).recruitment.id_params == ("PROLIFIC_PID", "workerId")
    server = server_factory(study=path)
    old_links = server.tokens()

    def join(query):
        status, headers, body = _request(server, "GET", f"/join?{query}")
        return status, headers.get("location", ""), body

    status, first, _ = join("PROLIFIC_PID=5f0c1a2b3c4d5e6f7a8b9c0d&STUDY_ID=s1")
    assert status == 303 and first.startswith("/p/")
    assert join("PROLIFIC_PID=5f0c1a2b3c4d5e6f7a8b9c0d")[1] == first  # the same slot again
    status, second, _ = join("workerId=A1B2C3")
    assert status == 303 and second != first
    assert join("PROLIFIC_PID=another")[0] == 409  # two slots, both taken
    assert join("PROLIFIC_PID=<script>")[0] == 400
    assert join("STUDY_ID=s1")[0] == 400
    # A claimed slot has a new token: the old link of that slot opens nothing any more.
    assert [_request(server, "GET", f"/api/p/{t}")[0] for t in old_links] == [404, 404]
    token = first.rsplit("/", 1)[1]
    p = SimulatedParticipant(server.url, token, teacher="noisy")
    p.consent()
    asyncio.run(p.teach())
    assert p.questionnaire()["ok"]
    info = json.loads(_request(server, "GET", f"/api/p/{token}")[2])
    assert info["phase"] == "done"
    assert info["completion_url"] == "https://app.prolific.com/submissions/complete?cc=C1234"
    # One participant id everywhere: file name, session metadata, dashboard, answers.csv.
    pid = participant_id(token_hash(token))
    (session,) = sorted((server.root / "sessions").glob("*.db"))
    assert session.name.startswith(pid + "-")
    assert read_session(session, with_steps=False).config["study"]["participant"] == pid
    auth = {"authorization": f"Bearer {ADMIN}"}
    rows = json.loads(_request(server, "GET", "/admin/api/progress", headers=auth)[2])["participants"]
    assert [(r["participant"] == pid, r["panel_id"]) for r in rows] == [
        (True, "5f0c1a2b3c4d5e6f7a8b9c0d"), (False, "A1B2C3")]
    assert rows[0]["finished"] and rows[0]["questionnaire_shown"]
    answers = list(csv.DictReader(io.StringIO(
        _request(server, "GET", "/admin/download/answers.csv", headers=auth)[2].decode())))
    assert {(r["participant"], r["panel_id"]) for r in answers} == {(pid, "5f0c1a2b3c4d5e6f7a8b9c0d")}


def test_join_without_a_recruitment_table_is_not_found(server_factory):
    server = server_factory(participants=1, episodes=1)
    assert _request(server, "GET", "/join?PROLIFIC_PID=x")[0] == 404


@pytest.mark.parametrize("url", ["ftp://x.org", "https://x.org/study", "https://u:p@x.org",
                                 "https://x.org/?a=1", "study.example.org", "https://x.org:99999"])
def test_a_bad_public_url_is_one_line_and_exit_2(tmp_path, url):
    study = write_study(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "soaprl", "serve", str(study), "--root",
                           str(tmp_path / "root"), "--public-url", url],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert proc.returncode == 2
    assert proc.stderr.startswith("error:") and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "root").exists()  # refused before anything was made


def _fresh_postgres(url: str) -> str:
    """A new empty database on the test's PostgreSQL server; its URL."""
    import secrets

    import psycopg

    name = "recruit_" + secrets.token_hex(4)
    with psycopg.connect(url, autocommit=True) as conn:
        conn.execute(f"CREATE DATABASE {name}")
    return url.rsplit("/", 1)[0] + "/" + name


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_panel_claims_race_for_slots_without_losing_one(tmp_path, backend, request):
    url = (str(tmp_path / "study.db") if backend == "sqlite"
           else _fresh_postgres(request.getfixturevalue("postgres_url")))
    store = StudyStore(url, "pilot")
    for i in range(6):
        store.add_participant(f"token-{i}-" + "x" * 16, "c", ["cartpole"])
    tokens: dict[str, str | None] = {}
    # Two connections, as two server processes would have.
    other = StudyStore(url, "pilot")

    def claim(i):
        tokens[f"panel-{i}"] = (store, other)[i % 2].claim_slot(f"panel-{i}")

    threads = [threading.Thread(target=claim, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    given = [t for t in tokens.values() if t is not None]
    assert len(given) == 6 and len(set(given)) == 6  # six slots, six ids, two turned away
    assert all(store.participant(t) is not None for t in given)
    assert sorted(other.claim_slot(k) == v for k, v in tokens.items()) == [True] * 8
    store.close()
    other.close()
