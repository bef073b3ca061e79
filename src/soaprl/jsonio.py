"""Versioned JSON artifacts: every file says what it is, which format version, and who wrote it."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError, refuse_newer


def write_artifact(path: str | Path, kind: str, version: int, body: dict[str, Any]) -> Path:
    """Atomically write ``body`` with a header {kind, format_version, soaprl_version}."""
    from soaprl._version import __version__

    path = Path(path)
    doc = {"kind": kind, "format_version": version, "soaprl_version": __version__, **body}
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise SoaprlError(f"cannot write {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
    os.replace(tmp, path)
    return path


def read_artifact(path: str | Path, kind: str, max_version: int) -> dict[str, Any]:
    """Read a file written by :func:`write_artifact`, checking its kind and version."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise SoaprlError(f"{path}: no such file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SoaprlError(f"{path}: not a valid JSON file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("kind") != kind:
        found = doc.get("kind") if isinstance(doc, dict) else type(doc).__name__
        raise SoaprlError(f"{path}: expected a {kind} file, found {found!r}")
    refuse_newer(path, f"{kind} format", doc.get("format_version"), max_version)
    return doc
