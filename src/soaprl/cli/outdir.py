"""A ``reproduce`` folder: reproduce's own, and no figure left that the report no longer shows.

Reproduce writes report.md, summary.json, figures and its results store into its folder.
It does so only into a folder it made (marked by `FOLDER_MARKER`, or the figures
manifest of earlier versions) or an empty one, and never where an entry is a symbolic link:
a user's own report.md there is not overwritten, nor a file outside written through a link
(`soaprl.paths.claim_folder`).

``reproduce --figure 2`` into a folder of an earlier full run rewrites report.md with one
figure; the other figures' images would stay beside it and look current. A manifest
(`MANIFEST`) lists the images reproduce wrote there; after a run, those the new report
does not link are removed. Images the manifest does not list (put there by someone else)
are never touched.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from soaprl.errors import SoaprlError
from soaprl.limits import load_json
from soaprl.paths import MANIFEST

IMAGE_SUFFIXES = (".png", ".svg", ".pdf")
_LINK = re.compile(r"\]\(([^)\s]+)\)")


def _linked_stems(report: Path) -> set[str]:
    try:
        text = report.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return set()
    return {Path(name).stem for name in _LINK.findall(text) if Path(name).suffix in IMAGE_SUFFIXES}


def _read_manifest(path: Path) -> set[str]:
    try:
        names = load_json(path.read_text(encoding="utf-8"), str(path))
    except (OSError, ValueError, SoaprlError):
        return set()
    if not isinstance(names, list):
        return set()
    # Plain names of image files only: a manifest never points outside the folder.
    return {n for n in names if isinstance(n, str) and "/" not in n and "\\" not in n
            and not n.startswith(".") and Path(n).suffix in IMAGE_SUFFIXES}


def prune_stale_figures(out: Path, report_name: str = "report.md") -> list[str]:
    """Remove images reproduce wrote in ``out`` that its report no longer links; record the
    rest in the manifest. Returns the names removed."""
    out = Path(out)
    keep = _linked_stems(out / report_name)
    manifest = out / MANIFEST
    removed = []
    for name in sorted(_read_manifest(manifest)):
        path = out / name
        if Path(name).stem not in keep and path.is_file():
            try:
                path.unlink()
                removed.append(name)
            except OSError:
                pass  # left in place; the report still does not link it
    current = sorted(p.name for p in out.iterdir()
                     if p.is_file() and p.suffix in IMAGE_SUFFIXES and p.stem in keep)
    tmp = out / f"{MANIFEST}.tmp"
    try:
        tmp.write_text(json.dumps(current, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, manifest)
    except BaseException as exc:  # a Ctrl-C here too leaves no temporary manifest
        tmp.unlink(missing_ok=True)
        if not isinstance(exc, OSError):
            raise
    return removed
