"""Checks that a file can be written before any work is done for it.

A command that teaches for minutes and then cannot write its result has wasted those
minutes; one that fails half-way leaves temporary files behind. These checks run first and
say in one line what is wrong with the place: a directory where a file is meant, a name
longer than the file system takes (counting the temporary and journal names written beside
it), a parent that is a file, a folder that cannot be written, or a file that exists.
"""

from __future__ import annotations

import os
from pathlib import Path

from soaprl.errors import SoaprlError

#: What :func:`tempfile.mkstemp` adds to a prefix and suffix (eight random characters).
MKSTEMP_RANDOM = 8


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return 255


def existing_ancestor(path: Path) -> Path:
    """The nearest ancestor of ``path`` that exists (a folder, or a file in the way)."""
    here = path.absolute().parent
    while not _exists(here) and here != here.parent:
        here = here.parent
    return here


def _exists(path: Path) -> bool:
    try:
        return path.exists()
    except OSError:  # e.g. a name too long: it cannot exist
        return False


def check_folder_writable(folder: Path, what: str) -> None:
    """Refuse a folder that cannot be created or written into (one line naming it)."""
    folder = Path(folder)
    limit = _name_max(existing_ancestor(folder / "x"))
    for part in folder.absolute().parts:
        if len(os.fsencode(part)) > limit:
            raise SoaprlError(f"{folder}: the name {part[:20]}... is longer than this file system "
                              f"takes ({limit} bytes)")
    if folder.exists() and not folder.is_dir():
        raise SoaprlError(f"{folder}: exists and is not a directory ({what})")
    anchor = folder if folder.exists() else existing_ancestor(folder / "x")
    if not anchor.is_dir():
        raise SoaprlError(f"{folder}: {anchor} is a file, not a directory ({what})")
    # Effective ids: what the open() that follows is checked against (set-uid, sudo -u).
    effective = os.access in os.supports_effective_ids
    if not os.access(anchor, os.W_OK | os.X_OK, effective_ids=effective):
        raise SoaprlError(f"{folder}: cannot write into {anchor} (permission denied)")


def check_new_file(path: Path, what: str, *, longest: str | None = None, overwrite: bool = True,
                   force_hint: str = "--force") -> None:
    """Refuse early a ``what`` file at ``path`` that could not be written.

    ``longest`` is the longest file name writing it creates beside it (a temporary or journal
    name; default: the name itself); ``overwrite`` False refuses an existing file, naming
    ``force_hint`` as the way to replace it.
    """
    path = Path(path)
    name = longest or path.name
    limit = _name_max(existing_ancestor(path))
    if len(os.fsencode(name)) > limit:
        extra = len(os.fsencode(name)) - len(os.fsencode(path.name))
        raise SoaprlError(f"{path}: the file name is {len(os.fsencode(path.name))} bytes; a {what} "
                          f"name may have at most {limit - extra} here ({limit} less {extra} for the "
                          "temporary names written beside it)")
    if path.is_dir():
        raise SoaprlError(f"{path}: is a directory; give the {what} a file name")
    if path.exists() and not overwrite:
        raise SoaprlError(f"{path}: already exists; choose another name or add {force_hint} to replace it")
    check_folder_writable(path.parent if str(path.parent) else Path("."), f"the folder of the {what}")


def temp_artifact_name(path: Path) -> str:
    """The longest temporary name :func:`soaprl.jsonio.write_artifact` writes beside ``path``."""
    return f".{path.name}.{'x' * MKSTEMP_RANDOM}.tmp"
