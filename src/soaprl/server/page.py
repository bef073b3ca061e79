"""The participant's page and the admin dashboard: static HTML, CSS and JavaScript files.

They live in ``soaprl/server/static/`` (package data, in the wheel) and are served as they
are: no build step, no template. Nothing from a study file is ever put into them; the page
fetches the study's texts as JSON and shows them with ``textContent``, and the
Content-Security-Policy (`soaprl.server.app`) allows only these script files.
"""

from __future__ import annotations

from functools import cache
from importlib import resources

#: The files the server hands out (name -> media type); nothing else under static/ is served.
STATIC = {
    "participant.html": "text/html; charset=utf-8",
    "admin.html": "text/html; charset=utf-8",
    "style.css": "text/css; charset=utf-8",
    "participant.js": "text/javascript; charset=utf-8",
    "admin.js": "text/javascript; charset=utf-8",
}


@cache
def static_file(name: str) -> bytes:
    """The bytes of one of the `STATIC` files (KeyError for any other name)."""
    if name not in STATIC:
        raise KeyError(name)
    return (resources.files("soaprl.server") / "static" / name).read_bytes()
