"""Versioned JSON artifacts: every file says what it is, which format version, and who wrote it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError, refuse_newer
from soaprl.limits import load_json


def write_artifact(path: str | Path, kind: str, version: int, body: dict[str, Any]) -> Path:
    """Atomically write ``body`` with a header {kind, format_version, soaprl_version}.

    The file gets the mode a new file gets (0666 less the umask, as session files do), and
    no temporary file is left behind when writing fails.
    """
    from soaprl._version import __version__
    from soaprl.paths import atomic_write, check_output, temp_artifact_name

    path = Path(path)
    doc = {"kind": kind, "format_version": version, "soaprl_version": __version__, **body}
    # Never through a link, nor over a device: the one output check of every command.
    check_output(path, "file", force=True, longest=temp_artifact_name(path))
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except ValueError as exc:
        raise SoaprlError(f"cannot write {path}: {exc}") from None
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return path


def read_artifact(path: str | Path, kind: str, max_version: int) -> dict[str, Any]:
    """Read a file written by `write_artifact`, checking its kind and version."""
    path = Path(path)
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory, not a {kind} file")
    from soaprl.paths import special_kind

    special = special_kind(path)
    if special:  # /dev/zero would be read for ever, a FIFO blocks
        raise SoaprlError(f"{path}: is {special}, not a {kind} file")
    try:
        doc = load_json(path.read_bytes().decode("utf-8"), str(path))
    except FileNotFoundError:
        raise SoaprlError(f"{path}: no such file") from None
    except OSError as exc:
        raise SoaprlError(f"{path}: cannot read it ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SoaprlError(f"{path}: not a valid JSON file ({exc})") from None
    except RecursionError:
        raise SoaprlError(f"{path}: not a valid {kind} file (nested too deeply)") from None
    if not isinstance(doc, dict) or doc.get("kind") != kind:
        found = doc.get("kind") if isinstance(doc, dict) else type(doc).__name__
        raise SoaprlError(f"{path}: expected a {kind} file, found {found!r}")
    refuse_newer(path, f"{kind} format", doc.get("format_version"), max_version)
    return doc
