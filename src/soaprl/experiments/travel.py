"""Jobs that run on another host: what a job reads by path travels with it, checked by SHA-256.

A worker host of a Ray cluster has soaprl installed but not the driver's files. So before a
job leaves, `pack` copies into it the bytes of every task file its payload names (any
``"task"`` value that is a task-file path) with the Python modules beside that file (every
``*.py`` of its folder and every package folder the file refers to: what a task file may
import). On the worker, `run_packed` writes them into the job's private folder,
refuses any file whose SHA-256 differs from the one recorded when packing, points the
job's task-file paths at the copies (`soaprl.task.task_file_copies`) and runs it
there. A job that writes files (``files["out"]``, a teaching stage) writes them in a
private temporary directory (the task's copies too: 0700, made atomically, removed with the
job, holding only the manifest's files); they come back as bytes with their hashes,
and `unpack` moves them into place on the driver. The payload's key is computed before
packing and does not change, and the job reads the same bytes, so a job's numbers are the
same on every host.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.limits import load_toml
from soaprl.task import task_file_copies

#: Format of a packed job (``travel`` key); a worker refuses a newer one.
TRAVEL_FORMAT = 1
#: A task folder's files that travel may not exceed this many bytes in all.
MAX_BUNDLE_BYTES = 32 * 2**20


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _is_task_file(value: Any) -> bool:
    # The rule of soaprl.task.get_task: a path, not a registered name.
    return isinstance(value, str) and (value.endswith(".toml") or "/" in value)


def _task_paths(node: Any, found: set[str]) -> set[str]:
    """Every ``"task"`` value in a payload that names a task file."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "task" and _is_task_file(value):
                found.add(value)
            else:
                _task_paths(value, found)
    elif isinstance(node, list):
        for value in node:
            _task_paths(value, found)
    return found


def _refs(node: Any) -> set[str]:
    """Top-level module names of every ``"module:attribute"`` string in a task file."""
    if isinstance(node, dict):
        return set().union(*(_refs(v) for v in node.values())) if node else set()
    if isinstance(node, list):
        return set().union(*(_refs(v) for v in node)) if node else set()
    if isinstance(node, str) and ":" in node:
        return {node.split(":", 1)[0].split(".")[0]}
    return set()


def task_bundle(path: str | Path) -> dict[str, bytes]:
    """The files a task file needs, by path relative to its folder: itself and its modules."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SoaprlError(f"task file {path}: cannot read it ({exc.strerror or exc})") from None
    folder = path.resolve().parent
    files = {path.name: data}
    for module in sorted(folder.glob("*.py")):
        files[module.name] = module.read_bytes()
    try:
        refs = _refs(load_toml(data.decode("utf-8"), str(path)))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        refs = set()  # loading it on the worker says what is wrong, as it would here
    for top in sorted(refs):
        package = folder / top
        if top and package.is_dir():
            for module in sorted(package.rglob("*.py")):
                if "__pycache__" not in module.parts:
                    files[module.relative_to(folder).as_posix()] = module.read_bytes()
    size = sum(len(b) for b in files.values())
    if size > MAX_BUNDLE_BYTES:
        raise SoaprlError(f"task file {path}: its folder's modules are {size / 2**20:.0f} MB, more "
                          f"than the {MAX_BUNDLE_BYTES // 2**20} MB a job carries to another host; "
                          "keep the task file in a folder of its own")
    return files


def _manifest(files: dict[str, bytes]) -> dict[str, Any]:
    return {name: {"sha256": _sha256(data), "data": data} for name, data in files.items()}


def _materialize(manifest: dict[str, Any], into: Path, what: str) -> None:
    """Write a manifest's files under ``into``, refusing a wrong hash or a path leaving it."""
    root = into.resolve()
    for name, entry in manifest.items():
        target = (root / name).resolve()
        if root not in target.parents:
            raise SoaprlError(f"{what}: file name {name!r} leaves its folder")
        data = entry["data"]
        if _sha256(data) != entry["sha256"]:
            raise SoaprlError(f"{what}: {name} arrived with SHA-256 {_sha256(data)[:12]}, "
                              f"not the {entry['sha256'][:12]} it was sent with")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def pack(call: dict[str, Any]) -> dict[str, Any]:
    """A job (``{"payload", "files"}``) with the bytes of every task file it names."""
    # A path that is no file here (say, recorded in a reward learned elsewhere) stays as it
    # is: the job reports it on the worker exactly as it would here.
    tasks = sorted(p for p in _task_paths(call["payload"], set()) if Path(p).is_file())
    return {
        "travel": TRAVEL_FORMAT,
        "call": call,
        "tasks": {path: {"name": Path(path).name, "files": _manifest(task_bundle(path))}
                  for path in tasks},
    }


def run_packed(packed: dict[str, Any], fn: Callable[[dict[str, Any]], Any]) -> dict[str, Any]:
    """Run a `pack`-ed job with ``fn`` in a private directory; its result and output files.

    Returns ``{"result", "files", "node"}``: ``files`` are the bytes (with hashes) written
    under the job's ``files["out"]``, ``node`` the host's address (where it ran).
    """
    if packed.get("travel", 0) > TRAVEL_FORMAT:
        raise SoaprlError(f"a job packed in travel format {packed['travel']}; this soaprl reads "
                          f"{TRAVEL_FORMAT}: install the driver's soaprl version on every host")
    call = packed["call"]
    with tempfile.TemporaryDirectory(prefix="soaprl-job-") as tmp:
        work = Path(tmp)
        where: dict[str, Path] = {}
        for i, (path, task) in enumerate(packed["tasks"].items()):
            copy = _task_copy(task["files"], f"task file {path}", work / f"task-{i}")
            where[path] = copy / task["name"]
        files = dict(call.get("files", {}))
        out = files.get("out")
        if out is not None:
            files["out"] = str(work / "out" / Path(out).name)
        # The payload keeps the driver's paths (they are in its key and in what it records);
        # get_task loads the copies for them.
        with task_file_copies(where):
            result = fn({**call, "files": files})
        made: dict[str, bytes] = {}
        if out is not None and Path(files["out"]).is_dir():
            made = {p.relative_to(files["out"]).as_posix(): p.read_bytes()
                    for p in sorted(Path(files["out"]).rglob("*")) if p.is_file()}
        return {"result": result, "files": _manifest(made), "node": _node_address()}


def _task_copy(manifest: dict[str, Any], what: str, into: Path) -> Path:
    """The job's own copy of a task's files: written into ``into``, a folder inside the job's
    private temporary directory (mode 0700, made atomically by ``mkdtemp``, removed with the
    job), so no other user of the host can plant or change a file there.

    A shared, predictable folder under the temp dir would let anyone who can write there plant
    a module that the task file's imports then run. The copy is checked to hold exactly the
    manifest's files, each with its recorded SHA-256, before the task is loaded from it.
    """
    into.mkdir(mode=0o700)
    _materialize(manifest, into, what)
    found = {p.relative_to(into).as_posix() for p in into.rglob("*")
             if p.is_file() and "__pycache__" not in p.parts}
    if found != set(manifest):
        extra = sorted(found - set(manifest)) or sorted(set(manifest) - found)
        raise SoaprlError(f"{what}: the job's copy holds {extra[0]!r}, which its manifest does not "
                          "name")
    for name, entry in manifest.items():
        if _sha256((into / name).read_bytes()) != entry["sha256"]:
            raise SoaprlError(f"{what}: the copy of {name} in {into} was changed while the job ran")
    return into


def unpack(reply: dict[str, Any], call: dict[str, Any]) -> Any:
    """The result of a job run by `run_packed`, its output files moved into place here.

    The files are written to a private folder beside ``files["out"]`` and renamed into place,
    as a teaching stage does, so a folder is never half there; one already there (the same
    deterministic job, finished earlier) is kept.
    """
    out = call.get("files", {}).get("out")
    if out is not None and reply["files"]:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        try:
            _materialize(reply["files"], work, f"the output of job {out.name}")
            os.rename(work, out)
        except OSError:
            shutil.rmtree(work, ignore_errors=True)
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
    return reply["result"]


def _node_address() -> str:
    try:
        import ray

        return str(ray.util.get_node_ip_address())
    except Exception:  # not inside Ray, or no address: the host name says enough
        import socket

        return socket.gethostname()
