"""Checks that a file can be written before any work is done for it, and safe writes.

A command that teaches for minutes and then cannot write its result has wasted those
minutes; one that fails half-way leaves temporary files behind. These checks run first and
say in one line what is wrong with the place: a directory where a file is meant, a name
longer than the file system takes (counting the temporary and journal names written beside
it), a parent that is a file, a folder that cannot be written, or a file that exists.

`check_output` is the one check every output option of every command goes through: it
adds a symbolic link (never written through, nor replaced), a device or special file, and
the command's own inputs (never overwritten, whatever ``--force``). `atomic_write`
writes through a temporary file renamed into place.
"""

from __future__ import annotations

import os
import re
import stat
from collections.abc import Callable
from pathlib import Path

from soaprl.errors import SoaprlError

#: What `tempfile.mkstemp` adds to a prefix and suffix (eight random characters).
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
    """The longest temporary name `soaprl.jsonio.write_artifact` writes beside ``path``."""
    return f".{path.name}.{'x' * MKSTEMP_RANDOM}.tmp"


def special_kind(path: Path) -> str | None:
    """What a path that is not a regular file or folder is (``a character device``...), else None."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return None
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None


def same_file(a: Path | str, b: Path | str) -> bool:
    """Whether two paths name one file: the same inode, or (not yet existing) the same place."""
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+:/")


def looks_like_url(path: Path | str) -> bool:
    """Whether a path given on the command line is a URL (``mysql://host/db``; a Path folds
    its ``//``): soaprl would otherwise make a folder named ``mysql:``."""
    return bool(_URL.match(str(path)))


def _scheme(path: Path | str) -> str:
    # Only the scheme is echoed: the rest of a URL may hold a password.
    return str(path).split(":", 1)[0]


def check_output(path: Path, what: str, *, inputs: tuple[Path | str | None, ...] | list = (),
                 force: bool = False, exist_ok: bool = False, longest: str | None = None,
                 force_hint: str = "--force") -> None:
    """The one check of every output a command writes, before any work starts.

    Refuses, in one line: a symbolic link at ``path`` (dangling or not: soaprl never writes
    through a link nor replaces one), a device, FIFO or socket (only regular files are
    replaced), the file of one of the command's own ``inputs`` (the same inode, whatever its
    name: even ``force`` does not make an input its own output), an existing file unless
    ``force`` (or ``exist_ok``, for a file the command continues, like a results store), and
    everything `check_new_file` refuses. (A store the command continues is then checked for
    its kind by `soaprl.store.sqlite.refuse_other_kind`.)
    """
    path = Path(path)
    if looks_like_url(path):
        raise SoaprlError(f"{_scheme(path)}://...: looks like a URL, not a file name; give the {what} "
                          "a path")
    if path.is_symlink():
        target = os.readlink(path)
        raise SoaprlError(f"{path}: is a symbolic link (to {target}); soaprl neither writes "
                          f"through a link nor replaces one: give the {what} a real path")
    try:
        st = os.lstat(path)
    except OSError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode) and not stat.S_ISDIR(st.st_mode):
        raise SoaprlError(f"{path}: is a device or special file, not a regular file; give the "
                          f"{what} a file name")
    for source in inputs:
        if source is not None and same_file(path, source):
            same = "" if Path(source).absolute() == path.absolute() else f" ({source})"
            raise SoaprlError(f"{path}: is also an input of this command{same}; write the {what} "
                              "to another file (an input is never overwritten, not even with "
                              f"{force_hint})")
    check_new_file(path, what, longest=longest, overwrite=force or exist_ok, force_hint=force_hint)


def check_output_folder(folder: Path, what: str) -> None:
    """`check_folder_writable`, and no symbolic link or special file as the folder."""
    folder = Path(folder)
    if looks_like_url(folder):
        raise SoaprlError(f"{_scheme(folder)}://...: looks like a URL, not a folder; give {what} a path")
    if folder.is_symlink():
        raise SoaprlError(f"{folder}: is a symbolic link (to {os.readlink(folder)}); give "
                          f"{what} a real path")
    if folder.exists() and not folder.is_dir():
        kind = "a regular file" if folder.is_file() else "a device or special file"
        raise SoaprlError(f"{folder}: exists and is {kind}, not a directory ({what})")
    check_folder_writable(folder, what)


def new_file_mode() -> int:
    """0666 less the umask: the mode ``open()`` gives a new file (SQLite's own default)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: Path, write: Callable[[Path], None]) -> Path:
    """Write ``path`` by ``write(tmp)`` into a temporary file beside it, then rename.

    The rename replaces a regular file only (a link or device there is refused, see
    `check_output`); readers never see a half-written file, and no temporary file is
    left when writing fails. The file gets 0666 less the umask, as ``open()`` would give.
    """
    import tempfile

    path = Path(path)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        check_output(path, "file", force=True)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise SoaprlError(f"cannot write {path}: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, new_file_mode())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise SoaprlError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


#: The file that marks a folder as reproduce's own (the only kind it writes into when not empty).
FOLDER_MARKER = ".soaprl-reproduce"
#: The list of image files reproduce wrote in its folder.
MANIFEST = ".soaprl-figures.json"


def claim_folder(out: Path, command: str, inputs: list[Path] | tuple[Path, ...] = (), *,
                 markers: tuple[str, ...] = (FOLDER_MARKER, MANIFEST),
                 replaced: str = "its report.md, summary.json and figures would be replaced",
                 option: str = "--out") -> None:
    """Refuse, before any job, a folder ``command`` may not write into.

    Allowed: a new or empty folder, or one an earlier run marked (holding one of
    ``markers``: reproduce's, or ``serve``'s study folder). Refused: a link or special file as
    the folder, a non-empty folder of someone else's (what ``replaced`` says would be
    overwritten), any symbolic link or special file inside (a write would go through it), and
    a folder holding one of the command's inputs (its configs). Nothing is written here:
    `mark_folder` marks it once the work starts.
    """
    out = Path(out)
    check_output_folder(out, f"{option} (the {command} folder)")
    if out.is_dir():
        entries = list(out.iterdir())
        ours = any((out / m).is_file() and not (out / m).is_symlink() for m in markers)
        if entries and not ours:
            raise SoaprlError(f"{out}: is not empty and was not made by soaprl {command}; choose "
                              f"another {option} ({replaced})")
        for entry in entries:
            mode = entry.lstat().st_mode
            if stat.S_ISLNK(mode) or not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                kind = "a symbolic link" if stat.S_ISLNK(mode) else "a device or special file"
                raise SoaprlError(f"{entry}: is {kind} inside the {command} folder; soaprl {command} "
                                  f"never writes through one: remove it or choose another {option}")
        for source in inputs:
            if any(same_file(source, entry) for entry in entries):
                raise SoaprlError(f"{source}: is an input of this command inside its output "
                                  f"folder; choose another {option}")


def mark_folder(out: Path, command: str, marker: str = FOLDER_MARKER) -> None:
    """Create ``out`` and mark it as ``command``'s own (before its first file is written)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / marker).write_text(f"made by soaprl {command}; it may replace the files "
                                         "it wrote here\n")
    except OSError as exc:
        raise SoaprlError(f"cannot write into {out}: {exc.strerror}") from None
