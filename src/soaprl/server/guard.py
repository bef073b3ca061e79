"""HTTP hardening of the study server: security headers, the Origin check, bounded bodies.

`Guard` is an ASGI middleware around the whole app, so every route and the socket upgrade
get it without doing anything themselves:

- every response carries a Content-Security-Policy that allows only the server's own script
  and style files (no inline script), ``X-Frame-Options: DENY``, ``Referrer-Policy:
  no-referrer`` and ``X-Content-Type-Options: nosniff``; the participant and admin routes
  (``/p/``, ``/api/``, ``/join``, ``/admin``) also ``Cache-Control: no-store``;
- a state-changing request (anything but GET/HEAD/OPTIONS) and every socket upgrade whose
  ``Origin`` is neither the server's own origin (the ``Host`` it was reached at) nor the
  ``--public-url``'s is refused (403; a socket is closed before it is accepted). A request
  without ``Origin`` is not a browser's cross-site request and passes (the simulated
  participants, curl).

`read_body` reads a request body with a counter and stops at the limit, so an oversized
body is refused (413) without being held in memory.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

from starlette.datastructures import Headers, MutableHeaders
from starlette.requests import Request
from starlette.responses import JSONResponse

from soaprl.errors import SoaprlError

Scope = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[MutableMapping[str, Any]]]
Send = Callable[[MutableMapping[str, Any]], Awaitable[None]]

#: The policy of every response: the server's own files only, data: images (the frames).
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'")
HEADERS = (
    (b"content-security-policy", CSP.encode()),
    (b"x-frame-options", b"DENY"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-content-type-options", b"nosniff"),
)
#: Routes whose responses are never cached (participant state, tokens, the dashboard).
NO_STORE = ("/p/", "/api/", "/join", "/admin", "/ws/")
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}


class BodyTooLarge(SoaprlError):
    """A request body over the route's limit (answered 413)."""


def url_origin(url: str) -> str:
    """``scheme://host[:port]`` of a URL, lower-cased (the form browsers send as Origin)."""
    parts = urlsplit(url)
    return f"{parts.scheme}://{parts.netloc}".lower()


def origin_allowed(scope: Scope, public_origin: str | None = None) -> bool:
    """Whether a request's or socket's ``Origin`` may act on this server.

    Allowed: no ``Origin`` header (not a browser's cross-site request), the origin the server
    was reached at (scheme and ``Host``), or ``public_origin`` (the ``--public-url``'s, for a
    server behind a proxy). The socket handler can call this too; `Guard` already does.
    """
    headers = Headers(scope=scope)
    origin = headers.get("origin")
    if origin is None:
        return True
    origin = origin.strip().lower()
    scheme = {"ws": "http", "wss": "https"}.get(scope.get("scheme", "http"), scope.get("scheme", "http"))
    host = headers.get("host")
    if host and origin == f"{scheme}://{host}".lower():
        return True
    return public_origin is not None and origin == public_origin


class Guard:
    """The ASGI middleware described in the module docstring."""

    def __init__(self, app: Callable[[Scope, Receive, Send], Awaitable[None]],
                 public_origin: str | None = None) -> None:
        self.app = app
        self.public_origin = public_origin

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        if kind == "websocket":
            if not origin_allowed(scope, self.public_origin):
                await receive()  # websocket.connect
                await send({"type": "websocket.close", "code": 1008})  # refused before accept: 403
                return
            await self.app(scope, receive, send)
            return

        no_store = path.startswith(NO_STORE)

        async def send_headers(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in HEADERS:
                    headers[name.decode()] = value.decode()
                if no_store:
                    headers["cache-control"] = "no-store"
                elif "cache-control" not in headers:
                    headers["cache-control"] = "no-cache"
            await send(message)

        if scope.get("method", "GET") not in SAFE_METHODS and not origin_allowed(scope, self.public_origin):
            response = JSONResponse({"error": "request from another site refused"}, status_code=403)
            await response(scope, receive, send_headers)
            return
        await self.app(scope, receive, send_headers)


async def read_body(request: Request, limit: int) -> bytes:
    """The request's body, read with a counter: `BodyTooLarge` as soon as it passes ``limit``."""
    declared = request.headers.get("content-length")
    if declared is not None:
        if not declared.strip().isdigit():
            raise SoaprlError("bad Content-Length")
        if int(declared) > limit:
            raise BodyTooLarge(f"request too large (at most {limit // 1024} KB)")
    size = 0
    chunks = []
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise BodyTooLarge(f"request too large (at most {limit // 1024} KB)")
        chunks.append(chunk)
    return b"".join(chunks)
