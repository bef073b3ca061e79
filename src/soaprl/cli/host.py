"""The host process's state that a command may change, saved before and put back after.

`soaprl.cli.main.main` runs inside other programs too (a test suite, a notebook, a script
that embeds the CLI). Whatever a command installs for its own run (signal handlers, the
umask, the working directory, environment variables, warnings filters, logging handlers,
numba's thread count, the stream ``sys.stdout`` names) must be gone when it returns, or the
host inherits it: a SIGTERM handler left behind, for one, makes every process the host forks
afterwards ignore ``Pool.terminate()``.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import warnings
from collections.abc import Iterator
from typing import Any

#: The signals whose handlers the CLI installs (`soaprl.cli.interrupt`).
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _handlers() -> dict[int, Any]:
    return {int(s): signal.getsignal(s) for s in SIGNALS}


def _logging_state() -> dict[str, tuple[list[logging.Handler], int, bool, bool]]:
    """Handlers, level, propagate and disabled of the root logger and every logger made so far."""
    loggers: dict[str, logging.Logger] = {"": logging.getLogger()}
    for name, logger in list(logging.Logger.manager.loggerDict.items()):
        if isinstance(logger, logging.Logger):
            loggers[name] = logger
    return {name: (list(lg.handlers), lg.level, lg.propagate, lg.disabled)
            for name, lg in loggers.items()}


def _numba_threads() -> int | None:
    numba = sys.modules.get("numba")
    if numba is None:
        return None
    try:
        return int(numba.get_num_threads())
    except Exception:  # noqa: BLE001 (a numba without a threading layer: nothing to restore)
        return None


@contextlib.contextmanager
def kept_as_found(*, signals: bool = True) -> Iterator[None]:
    """Run the body, then restore the process state it changed (see the module docstring).

    ``signals=False`` leaves the signal handlers as the body left them: the command's own
    process keeps recording a late Ctrl-C while it shuts down (`soaprl.cli.interrupt.hold`).
    """
    handlers = _handlers() if signals else {}
    mask = os.umask(0o077)
    os.umask(mask)
    try:
        cwd: str | None = os.getcwd()
    except OSError:  # the host's cwd was removed: nothing to go back to
        cwd = None
    environ = dict(os.environ)
    logs = _logging_state()
    disabled = logging.root.manager.disable
    threads = _numba_threads()
    stdout, stderr = sys.stdout, sys.stderr
    try:
        with warnings.catch_warnings():
            yield
    finally:
        sys.stdout, sys.stderr = stdout, stderr
        if threads is not None and _numba_threads() != threads:
            with contextlib.suppress(Exception):
                sys.modules["numba"].set_num_threads(threads)
        for name, (kept, level, propagate, off) in logs.items():
            logger = logging.getLogger(name or None)
            logger.handlers[:] = kept
            logger.setLevel(level)
            logger.propagate, logger.disabled = propagate, off
        logging.disable(disabled)
        for name in set(os.environ) - set(environ):
            os.environ.pop(name, None)
        for name, value in environ.items():
            if os.environ.get(name) != value:
                os.environ[name] = value
        if cwd is not None and _getcwd() != cwd:
            with contextlib.suppress(OSError):
                os.chdir(cwd)
        os.umask(mask)
        for signum, handler in handlers.items():
            if handler is not None and signal.getsignal(signum) is not handler:
                with contextlib.suppress(ValueError, OSError):  # not the main thread
                    signal.signal(signum, handler)


def _getcwd() -> str | None:
    try:
        return os.getcwd()
    except OSError:
        return None


@contextlib.contextmanager
def json_stdout() -> Iterator[None]:
    """While ``--json`` is on, stdout holds only the command's one JSON object.

    ``sys.stdout`` and file descriptor 1 (which pool workers inherit) point to stderr, so
    whatever a task function prints lands there; `soaprl.cli.emit` writes the JSON object to
    the real stdout (`soaprl.cli.json_out`). Both are put back after.
    """
    import soaprl.cli as cli

    real = sys.stdout
    saved: int | None = None
    try:
        real.flush()
        if real.fileno() == 1:
            sys.stderr.flush()
            saved = os.dup(1)
            os.dup2(2, 1)
    except (AttributeError, OSError, ValueError):  # not a real file (a test's capture): Python level only
        saved = None
    out = os.fdopen(saved, "w", closefd=False) if saved is not None else real
    cli.json_out, sys.stdout = out, sys.stderr
    try:
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            sys.stderr.flush()
        sys.stdout, cli.json_out = real, None
        if saved is not None:
            with contextlib.suppress(OSError, ValueError):
                out.flush()
            os.dup2(saved, 1)
            os.close(saved)
