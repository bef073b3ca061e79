"""TOML task files: any gymnasium env as a soaprl task, declared in one file.

A task file holds exactly the keyword arguments of [`soaprl.gym_task.gym_task`][soaprl.gym_task.gym_task]
(every
key is documented in docs/tasks.md)::

    name = "pendulum"
    env = "Pendulum-v1"
    controller = "controller:swing_up"        # resolved against this file's folder first
    success = "controller:balanced"

    [policy_features]
    dims = [0, 1]
    lows = [-3.141592653589793, -8.0]
    highs = [3.141592653589793, 8.0]
    counts = [12, 9]
    periodic = [true, false]

Loading is strict: an unknown or missing key, a value of the wrong type, an env that cannot
be made or a controller that cannot be called is a one-line [`SoaprlError`][soaprl.errors.SoaprlError] naming
the file and the key. The task's [`source_hash`][soaprl.task.Task.source_hash] is the SHA-256 of the
file's bytes; sessions, rewards and results record it, and a task file edited since is refused.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from soaprl.errors import SoaprlError
from soaprl.gym_task import gym_task
from soaprl.limits import load_toml
from soaprl.task import Task, file_hash, get_task, task_names

#: The task-file format this soaprl reads (the optional ``format`` key).
TASK_FILE_FORMAT = 1
#: The largest task file read (a task file is a short TOML table; /dev/zero is not one).
MAX_TASK_FILE_BYTES = 1 << 20

#: Top-level keys: name -> (accepted TOML types, required).
KEYS: dict[str, tuple[tuple[type, ...], bool]] = {
    "format": ((int,), False),
    "name": ((str,), True),
    "description": ((str,), False),
    "env": ((str,), True),
    "make_kwargs": ((dict,), False),
    "controller": ((str,), True),
    "state": ((str,), False),
    "state_names": ((list,), False),
    "start_state": ((list,), False),
    "start_hook": ((str,), False),
    "reset_seed": ((int,), False),
    "max_steps": ((int,), False),
    "dt": ((int, float), False),
    "action_low": ((list,), False),
    "action_high": ((list,), False),
    "success": ((str,), False),
    "success_return": ((int, float), False),
    "failure": ((str,), False),
    "preference": ((str,), False),
    "policy_features": ((dict,), True),
    "reward_features": ((dict,), False),
    "reference_reward": ((dict,), False),
    "keys": ((dict,), False),
    "scenarios": ((dict,), False),
    "absorbing": ((bool,), False),
    "soap_update": ((str,), False),
    "soap_green_light": ((bool,), False),
    "outcome": ((dict,), False),
    "coach": ((dict,), False),
    "alone_seeds": ((list,), False),
    "green_light_alone": ((bool,), False),
    "search": ((dict,), False),
}

_CACHE: dict[tuple[str, str], Task] = {}


def load_task_file(path: str | Path) -> Task:
    """The [`Task`][soaprl.task.Task] a task file declares (cached per file content)."""
    import hashlib
    import stat

    path = Path(path)
    try:
        mode = path.stat().st_mode
        if not stat.S_ISREG(mode):
            kind = "a directory" if stat.S_ISDIR(mode) else "a device or special file"
            raise SoaprlError(f"task file {path}: is {kind}, not a TOML file")
        with path.open("rb") as fh:
            data = fh.read(MAX_TASK_FILE_BYTES + 1)  # bounded: never read a huge file whole
    except FileNotFoundError:
        raise SoaprlError(f"task file {path}: no such file") from None
    except OSError as exc:
        raise SoaprlError(f"task file {path}: cannot read it ({exc.strerror})") from None
    if len(data) > MAX_TASK_FILE_BYTES:
        raise SoaprlError(f"task file {path}: larger than {MAX_TASK_FILE_BYTES // 1024} KiB; a task "
                          "file is a short TOML table")
    digest = hashlib.sha256(data).hexdigest()  # of the bytes read: what is hashed is what is loaded
    key = (str(path.resolve()), digest)
    if key not in _CACHE:
        try:
            _CACHE[key] = _load(path, data, digest)
        except SoaprlError as exc:
            raise SoaprlError(f"task file {path}: {exc}") from None
    return _CACHE[key]


def _load(path: Path, data: bytes, digest: str) -> Task:
    try:
        doc = load_toml(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SoaprlError(f"not valid TOML ({' '.join(str(exc).split())})") from None
    check_keys(doc)
    if doc.get("format", TASK_FILE_FORMAT) > TASK_FILE_FORMAT:
        raise SoaprlError(f"format {doc['format']} is newer than this soaprl reads "
                          f"({TASK_FILE_FORMAT}); upgrade soaprl")
    name = doc["name"]
    if name in task_names():
        raise SoaprlError(f"name: {name!r} is a registered task's name; choose another")
    args = {k: v for k, v in doc.items() if k not in ("format", "name", "env")}
    return gym_task(name, doc["env"], **args, source=str(path.resolve()), source_hash=digest,
                    folder=path.resolve().parent)


def check_keys(doc: Mapping[str, Any]) -> None:
    """Refuse an unknown or missing top-level key, or a value of the wrong TOML type."""
    for key, value in doc.items():
        if key not in KEYS:
            raise SoaprlError(f"unknown key {key!r} (see docs/tasks.md for the keys)")
        types, _ = KEYS[key]
        if (isinstance(value, bool) and bool not in types) or not isinstance(value, types):
            expected = " or ".join(_TOML_NAMES[t] for t in types)
            raise SoaprlError(f"{key}: expected {expected}, got {type(value).__name__} {value!r}")
    for key, (_, required) in KEYS.items():
        if required and key not in doc:
            raise SoaprlError(f"missing key {key!r}")
    if "success" not in doc and "success_return" not in doc:
        raise SoaprlError("missing key 'success' (module:function(episode) -> bool) or "
                          "'success_return' (a number): the simulated teacher's green light")


_TOML_NAMES = {str: "a string", int: "an integer", float: "a number", list: "an array",
               dict: "a table", bool: "true or false"}


def task_for(recorded: Mapping[str, Any], what: str, override: str | Path | None = None) -> Task:
    """The task an artifact (a session's meta, a reward's header) was made with, checked.

    A task file's path and hash are recorded with the artifact; ``override`` (``--task FILE``)
    replaces the recorded path when the file moved. The task must have the recorded name and,
    for a task file, the recorded hash (an edited file is refused).
    """
    source = override if override is not None else recorded.get("task_file")
    name = recorded.get("task")
    if source is None:
        if not name:
            raise SoaprlError(f"{what} does not name its task")
        task = get_task(str(name))
    else:
        # A task file is code: one found through a path inside a file is never run. One this
        # process has loaded already (named by its user: a Python session that taught it) is
        # the same code, already run.
        loaded = _CACHE.get((str(Path(str(source)).resolve()), str(recorded.get("task_hash"))))
        if override is None:
            problem = recorded_task_check(recorded, what)  # the file as it is now: moved, edited
            if problem != "ok":
                raise SoaprlError(problem)
        if override is None and loaded is None:
            raise SoaprlError(f"{what} was made with the task file {source}; a task file is code, "
                              "so soaprl runs only one named on the command line: give it with "
                              f"--task {source} (task= in Python)")
        task = loaded if override is None else get_task(Path(str(source)))
    task.check_identity(recorded, what)
    return task


def recorded_task_check(recorded: Mapping[str, Any], what: str) -> str:
    """``ok``, or why the task an artifact records cannot be used, without running its code.

    A registered task is looked up by name; a task file is only hashed (its bytes against
    the recorded hash), never loaded: loading it would run its modules.
    """
    name = recorded.get("task")
    source = recorded.get("task_file")
    if source is None:
        if not name:
            return f"{what} does not name its task"
        return "ok" if str(name) in task_names() else f"{what} is for task {name!r}, which is not installed"
    path = Path(str(source))
    try:
        if not path.is_file() or path.stat().st_size > MAX_TASK_FILE_BYTES:
            raise OSError("not a task file")  # a device recorded as the path is never read
        digest = file_hash(path)
    except OSError:
        return (f"{what} was made with the task file {source}, which is gone; give its new place "
                "with --task FILE")
    stored = recorded.get("task_hash")
    if stored is not None and stored != digest:
        return (f"{what} was made with another version of the task file {source} (hash "
                f"{str(stored)[:10]} != {digest[:10]})")
    return "ok"
