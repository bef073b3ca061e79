"""The study server's web app (Starlette): participant pages, the live socket, the dashboard.

Routes (``{token}`` is a participant's random token; admin routes need the admin token in
the ``soaprl_admin`` cookie, which ``GET /admin?token=...`` sets (HttpOnly, SameSite=Strict)
before redirecting to ``/admin``, or in an ``Authorization: Bearer`` header, and refuse
without it):

- ``GET /p/{token}``: the participant's page (static files, `soaprl.server.page`).
- ``GET /api/p/{token}``: where the participant is and the study's texts (JSON);
  ``POST /api/p/{token}/consent`` (``{"consent": true|false}``),
  ``POST /api/p/{token}/questionnaire``.
- ``GET /join?<id_param>=...``: a recruiting panel's entry (``[recruitment]``): the panel's
  participant id gets a link slot (the same one again next time) and is sent to its page.
- ``WS /ws/{token}``: live teaching (`soaprl.server.live`).
- ``GET /admin``: the dashboard; ``GET /admin/api/progress``; ``GET /admin/download/answers.csv``;
  ``GET /admin/download/sessions.zip``.
- ``GET /static/{name}``: the pages' HTML, CSS and JavaScript.

Every response goes through `soaprl.server.guard.Guard` (security headers, the Origin check
of POSTs and socket upgrades).
"""

from __future__ import annotations

import asyncio
import hmac
import io
import json
import logging
import secrets
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Route, WebSocketRoute
from starlette.websockets import WebSocket, WebSocketDisconnect

from soaprl.errors import SoaprlError
from soaprl.server.guard import BodyTooLarge, Guard, read_body, url_origin
from soaprl.server.live import (
    Disconnected,
    LiveTeaching,
    MessageGate,
    ParticipantError,
    ProtocolError,
    parse_message,
    session_path,
)
from soaprl.server.page import STATIC, static_file
from soaprl.server.store import StaleWriter, StudyStore, participant_id, snapshot, token_hash
from soaprl.server.study import PANEL_ID_CHARS, PANEL_ID_MAX, Study
from soaprl.task import get_task

#: Largest request body the JSON routes read (bytes); a longer one is refused while it is read.
MAX_BODY = 64 * 1024
#: The cookie that carries the admin token after the first visit.
ADMIN_COOKIE = "soaprl_admin"


#: The close code of a connection another one took over (the page does not reconnect on it).
TAKEN_OVER = 4001
TAKEN_OVER_MESSAGE = "This study is open in another tab or window."


@dataclass
class Connection:
    """One participant's socket: the task teaching over it, and whether another took over."""

    teaching: asyncio.Task | None = None
    taken_over: bool = False

    def take_over(self) -> None:
        """A newer connection of the participant takes over: this one stops teaching (its
        session is closed as its task unwinds) and is told why."""
        self.taken_over = True
        if self.teaching is not None:
            self.teaching.cancel()


@dataclass
class ServerState:
    """What every route shares: the study, its store, the working folder, live connections."""

    study: Study
    store: StudyStore
    root: Path
    admin_hash: str
    #: The one live connection of each participant (token hash -> connection).
    live: dict[str, Connection] = field(default_factory=dict)
    #: Held by the connection teaching a participant's sessions: the next waits for it, so a
    #: session is opened only once the previous connection closed it.
    locks: dict[str, asyncio.Lock] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)

    def sessions_dir(self) -> Path:
        """Where sessions are taught."""
        return self.root / "sessions"


def ensure_participants(study: Study, store: StudyStore, links: Path, base_url: str) -> list[str]:
    """Create the study's missing participants (assigned counterbalanced, recorded); their links.

    Tokens are shown once (written to ``links``, mode 0600) and stored only hashed.
    """
    new = []
    while store.count() < study.participants:
        position = store.count()
        condition, tasks = study.assign(position)
        token = secrets.token_urlsafe(18)
        store.add_participant(token, condition.name, [t.ref for t in tasks])
        new.append(f"{base_url}/p/{token}")
    if new:
        links.parent.mkdir(parents=True, exist_ok=True)
        with open(links, "a") as fh:
            links.chmod(0o600)
            fh.writelines(line + "\n" for line in new)
    return new


def _participant(state: ServerState, token: str) -> dict[str, Any] | None:
    if len(token) > 100:
        return None
    return state.store.participant(token)


def _phase(state: ServerState, p: dict[str, Any]) -> str:
    if p["finished"]:
        return "done"
    if not p["consented"]:
        return "declined" if state.store.declined(p["token_hash"]) else "consent"
    prog = state.store.participants()[p["position"]]["progress"]
    taught = all(prog.get(ref, {}).get("green_light") for ref in p["task_order"])
    return "questionnaire" if taught else "teach"


def _admin_token_ok(state: ServerState, given: str) -> bool:
    return bool(given) and len(given) <= 200 and hmac.compare_digest(token_hash(given),
                                                                        state.admin_hash)


def _is_admin(state: ServerState, request: Request) -> bool:
    """The admin token came in the cookie or an ``Authorization: Bearer`` header (not the URL)."""
    given = request.cookies.get(ADMIN_COOKIE, "")
    auth = request.headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        given = auth[7:].strip()
    return _admin_token_ok(state, given)


async def _json_body(request: Request) -> Any:
    """The request's JSON body (at most `MAX_BODY` bytes, read with a counter)."""
    body = await read_body(request, MAX_BODY)
    try:
        return json.loads(body or b"{}")
    except (ValueError, RecursionError):  # RecursionError: nested too deep to parse
        raise SoaprlError("request body is not JSON (or nested too deeply)") from None


def _bad_body(exc: SoaprlError) -> JSONResponse:
    if isinstance(exc, BodyTooLarge):
        # Close the connection: the rest of the body is not read (nor waited for).
        return JSONResponse({"error": str(exc)}, status_code=413, headers={"connection": "close"})
    return JSONResponse({"error": str(exc)}, status_code=400)


def _anchors(qid: str) -> tuple[str, str]:
    """The ends of a 1..21 scale as the page labels them (NASA-TLX's own anchors)."""
    if qid == "tlx_performance":
        return "Perfect", "Failure"
    return "Very low", "Very high"


def _key_legend(study: Study) -> dict[str, list[str]]:
    """Action -> the labels of its keys (the study's ``[keys]`` applied), for the instructions."""
    from soaprl.teachers.keys import key_label

    return {action: [key_label(code) for code in codes]
            for action, codes in study.keymap().bindings.items()}


def _page(title: str, text: str, status: int) -> HTMLResponse:
    """A short fixed page (nothing from the request or the study file goes into it)."""
    return HTMLResponse(f'<!doctype html><html lang="en"><head><meta charset="utf-8"><meta name='
                        f'"viewport" content="width=device-width, initial-scale=1"><title>{title}'
                        f'</title><link rel="stylesheet" href="/static/style.css"></head><body>'
                        f'<main><h1>{title}</h1><p>{text}</p></main></body></html>',
                        status_code=status)


def build_app(state: ServerState, public_url: str | None = None) -> Starlette:
    """The Starlette app serving ``state``'s study, wrapped in `Guard`.

    ``public_url``: the address participants reach the server at (``serve --public-url``);
    its origin is accepted besides the server's own by the Origin check.
    """
    def not_found() -> JSONResponse:
        return JSONResponse({"error": "unknown participant link"}, status_code=404)

    async def page(request: Request) -> Response:
        if _participant(state, request.path_params["token"]) is None:
            return _page("Unknown link", "This study link is not known here. Check that you "
                         "opened the whole link you were given.", 404)
        return Response(static_file("participant.html"), media_type=STATIC["participant.html"])

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in STATIC:
            return Response("not found", status_code=404, media_type="text/plain")
        return Response(static_file(name), media_type=STATIC[name])

    async def where(request: Request) -> Response:
        p = _participant(state, request.path_params["token"])
        if p is None:
            return not_found()
        study = state.study
        phase = _phase(state, p)
        # The study's texts as JSON: the page shows them as text, never as HTML. The
        # condition is not sent (the participant need not know it).
        out: dict[str, Any] = {"title": study.title, "phase": phase, "consent": study.consent,
                               "instructions": study.instructions,
                               "tasks": [get_task(t).name for t in p["task_order"]],
                               "keys": _key_legend(study)}
        if phase == "questionnaire":
            state.store.mark(p["token_hash"], "questionnaire_shown")
            out["questions"] = [{"id": q.id, "text": q.text, "kind": q.kind,
                                 **(dict(zip(("low", "high"), _anchors(q.id), strict=True))
                                    if q.kind == "scale" else {})}
                                for q in study.questions]
        if phase == "done":
            out["completion_code"] = study.completion_code
            if study.recruitment is not None and study.recruitment.completion_url:
                out["completion_url"] = study.recruitment.completion_url
        return JSONResponse(out)

    async def consent(request: Request) -> Response:
        p = _participant(state, request.path_params["token"])
        if p is None:
            return not_found()
        try:
            body = await _json_body(request)
        except SoaprlError as exc:
            return _bad_body(exc)
        # {"consent": true|false}; {"agree": true} is the older form of yes.
        answer = body.get("consent", body.get("agree")) if isinstance(body, dict) else None
        if not isinstance(answer, bool):
            return JSONResponse({"error": 'consent needs {"consent": true} or {"consent": false}'},
                                status_code=400)
        if state.store.declined(p["token_hash"]):
            return JSONResponse({"error": "you declined to take part; this link is closed"},
                                status_code=409)
        if answer:
            state.store.mark(p["token_hash"], "consented")
        elif p["consented"]:
            return JSONResponse({"error": "you already agreed; to withdraw, contact the researcher"},
                                status_code=409)
        else:
            state.store.decline(p["token_hash"])
        return JSONResponse({"ok": True})

    async def questionnaire(request: Request) -> Response:
        p = _participant(state, request.path_params["token"])
        if p is None:
            return not_found()
        if _phase(state, p) != "questionnaire":
            return JSONResponse({"error": "the questionnaire comes after teaching"}, status_code=409)
        try:
            body = await _json_body(request)
        except SoaprlError as exc:
            return _bad_body(exc)
        try:
            if not isinstance(body, dict):
                raise SoaprlError("answers must be a JSON object")
            answers = {}
            for q in state.study.questions:
                value = body.get(q.id)
                if q.kind == "scale":
                    if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 21:
                        raise SoaprlError(f"{q.id}: answer a whole number from 1 to 21")
                    answers[q.id] = str(value)
                else:
                    if not isinstance(value, str) or len(value) > 5000:
                        raise SoaprlError(f"{q.id}: answer text (at most 5000 characters)")
                    answers[q.id] = value
            shown = p["questionnaire_shown"] or time.time()
            state.store.save_answers(p["token_hash"], answers, shown)
        except SoaprlError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        return JSONResponse({"ok": True, "completion_code": state.study.completion_code})

    async def socket(ws: WebSocket) -> None:
        p = _participant(state, ws.path_params["token"])
        await ws.accept()
        if p is None or not p["consented"]:
            text = "unknown participant link" if p is None else "consent first"
            await ws.send_json({"type": "error", "message": text, "fatal": True})
            await ws.close(code=4404 if p is None else 4403)
            return
        hashed = p["token_hash"]
        conn = Connection()
        # One live connection per participant: the newest takes over (registered before any
        # await, so of many opened at once exactly the last one stays).
        old = state.live.get(hashed)
        state.live[hashed] = conn
        if old is not None:
            old.take_over()
        lock = state.locks.setdefault(hashed, asyncio.Lock())
        inbox: asyncio.Queue = asyncio.Queue()
        log = logging.getLogger("soaprl.server")

        async def send(msg: dict[str, Any]) -> None:
            await ws.send_text(json.dumps(msg))

        async def read() -> None:
            gate = MessageGate()
            loop = asyncio.get_running_loop()
            try:
                while True:
                    raw = await ws.receive()
                    if raw["type"] == "websocket.disconnect":
                        break
                    verdict = gate.admit(loop.time())
                    if verdict != "read":
                        if verdict == "warn":
                            inbox.put_nowait(ProtocolError(
                                f"too many messages (more than {gate.rate:g} a second); "
                                f"{gate.dropped} dropped"))
                        continue
                    text = raw.get("text")
                    if text is None:
                        text = raw.get("bytes") or b""
                    try:
                        inbox.put_nowait(parse_message(text))
                    except ProtocolError as exc:
                        inbox.put_nowait(exc)
            except (WebSocketDisconnect, RuntimeError):
                pass
            finally:
                inbox.put_nowait(None)

        async def teach() -> None:
            async with lock:  # the previous connection's sessions are closed when it is free
                if conn.taken_over:
                    return
                live = LiveTeaching(state.study, state.store, p, state.sessions_dir(), send, inbox,
                                    stats=state.stats)
                await live.run()

        async def fatal(message: str, code: int = 1011) -> None:
            try:
                await send({"type": "error", "message": message, "fatal": True})
                await ws.close(code=code)
            except Exception:  # noqa: BLE001 (the socket is gone already)
                pass

        reader = asyncio.create_task(read())
        conn.teaching = asyncio.create_task(teach())
        try:
            await asyncio.wait({conn.teaching})  # the handler's own cancellation goes on below
            task = conn.teaching
            if task.cancelled():
                if conn.taken_over:
                    try:
                        await send({"type": "taken_over", "message": TAKEN_OVER_MESSAGE})
                        await ws.close(code=TAKEN_OVER)
                    except Exception:  # noqa: BLE001 (the socket is gone already)
                        pass
                return
            exc = task.exception()
            if exc is None:
                if conn.taken_over:  # taken over before it began
                    await send({"type": "taken_over", "message": TAKEN_OVER_MESSAGE})
                    await ws.close(code=TAKEN_OVER)
                else:
                    await ws.close()
            elif isinstance(exc, Disconnected | WebSocketDisconnect):
                pass
            elif isinstance(exc, ParticipantError | StaleWriter):
                log.warning("participant %s: %s", hashed[:16], exc)
                await fatal(str(exc))
            elif isinstance(exc, SoaprlError):
                # Its words may name the server's files: the server's log has them, the page not.
                log.error("participant %s: %s", hashed[:16], exc)
                await fatal("the server could not continue your session; the researcher can see "
                            "why in the server's log. Reload the page to try again.")
            else:
                log.error("live teaching failed", exc_info=exc)
                await fatal("internal error; reload the page")
        finally:
            if not conn.teaching.done():  # the handler itself was cancelled (server shutdown)
                conn.teaching.cancel()
                await asyncio.wait({conn.teaching})
            reader.cancel()
            if state.live.get(hashed) is conn:
                del state.live[hashed]

    def refuse() -> JSONResponse:
        return JSONResponse({"error": "admin token required"}, status_code=403)

    async def admin(request: Request) -> Response:
        given = request.query_params.get("token")
        if given is not None:
            # The first visit: the token moves from the URL into a cookie, and the address
            # bar (and history) keeps only /admin.
            if not _admin_token_ok(state, given):
                return _page("Admin token required", "This admin link is not valid here.", 403)
            response = RedirectResponse("/admin", status_code=303)
            secure = request.url.scheme == "https" or (public_url or "").startswith("https:")
            response.set_cookie(ADMIN_COOKIE, given, path="/admin", httponly=True,
                                samesite="strict", secure=secure)
            return response
        if not _is_admin(state, request):
            return _page("Admin token required", 'Open the admin link printed when the server '
                         'started (it ends in <code>/admin?token=...</code>) once; then '
                         '<a href="/admin">open the dashboard</a>.', 403)
        return Response(static_file("admin.html"), media_type=STATIC["admin.html"])

    async def progress(request: Request) -> Response:
        if not _is_admin(state, request):
            return refuse()
        rows = state.store.participants()
        extras = state.store.participant_extras()
        live = {participant_id(h) for h in state.live}
        for row in rows:
            hashed = row.pop("token_hash")
            row["participant"] = participant_id(hashed)
            row.update(extras.get(hashed, {}))
            row["tasks"] = [get_task(t).name for t in row.pop("task_order")]
            row["progress"] = {get_task(k).name: v for k, v in row["progress"].items()}
            row["connected"] = row["participant"] in live
        return JSONResponse({"study": state.study.name, "title": state.study.title,
                             "participants": rows, "frames": dict(state.stats)})

    async def join(request: Request) -> Response:
        recruitment = state.study.recruitment
        if recruitment is None:
            return _page("Not found", "This study does not recruit through a panel link.", 404)
        panel = next((request.query_params[k] for k in recruitment.id_params
                      if request.query_params.get(k)), None)
        if panel is None:
            return _page("Participant id missing", "This link needs your participant id from "
                         "the recruiting site. Open the study from there again.", 400)
        if len(panel) > PANEL_ID_MAX or not set(panel) <= PANEL_ID_CHARS:
            return _page("Participant id not valid", "The participant id in this link is not "
                         "valid. Open the study from the recruiting site again.", 400)
        token = state.store.claim_slot(panel)
        if token is None:
            return _page("The study is full", "Every place in this study is taken. Thank you "
                         "for your interest; please return the study on the recruiting site.", 409)
        return RedirectResponse(f"/p/{token}", status_code=303)

    async def answers_csv(request: Request) -> Response:
        if not _is_admin(state, request):
            return refuse()
        return Response(state.store.answers_csv(), media_type="text/csv",
                        headers={"content-disposition": f"attachment; filename={state.study.name}"
                                                        "-answers.csv"})

    async def sessions_zip(request: Request) -> Response:
        if not _is_admin(state, request):
            return refuse()
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in study_sessions(state):
                zf.writestr(name, data)
        return Response(buf.getvalue(), media_type="application/zip",
                        headers={"content-disposition": f"attachment; filename={state.study.name}"
                                                        "-sessions.zip"})

    routes = [
        Route("/p/{token}", page),
        Route("/static/{name}", static),
        Route("/join", join),
        Route("/api/p/{token}", where),
        Route("/api/p/{token}/consent", consent, methods=["POST"]),
        Route("/api/p/{token}/questionnaire", questionnaire, methods=["POST"]),
        WebSocketRoute("/ws/{token}", socket),
        Route("/admin", admin),
        Route("/admin/api/progress", progress),
        Route("/admin/download/answers.csv", answers_csv),
        Route("/admin/download/sessions.zip", sessions_zip),
    ]
    app = Starlette(routes=routes)
    app.add_middleware(Guard, public_origin=url_origin(public_url) if public_url else None)
    return app


def study_sessions(state: ServerState) -> list[tuple[str, bytes]]:
    """(file name, bytes) of every committed session: PostgreSQL's copies, else the files."""
    out = []
    if state.store.postgres:
        for hashed, ref, data in state.store.session_copies():
            out.append((session_path(Path("."), hashed, get_task(ref)).name, data))
        return out
    for row in state.store.participants():
        for ref in row["task_order"]:
            path = session_path(state.sessions_dir(), row["token_hash"], get_task(ref))
            if path.exists():
                out.append((path.name, snapshot(path)))
    return out
