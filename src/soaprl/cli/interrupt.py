"""What a command has kept so far, for the one line printed when Ctrl-C stops it.

A long command (teach, train, reproduce, demo) registers a note with `set_note`; when
the user presses Ctrl-C, `soaprl.cli.main.main` prints ``interrupted: <note>`` and exits
130 (143 after a SIGTERM, handled the same way). The note is a callable so it reports the
count at the moment of the interruption.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from types import FrameType

_note: Callable[[], str] | None = None
_received = False
_signum = int(signal.SIGINT)
#: Delay before a signal that landed in a finalizer is delivered again.
_REDELIVER_S = 0.005


def watch_ctrl_c() -> None:
    """Remember a Ctrl-C (or a SIGTERM), then raise KeyboardInterrupt as Python does.

    Typer turns KeyboardInterrupt into a return value of 130 (with standalone mode off), so
    the CLI could not otherwise tell an interruption from an exit code. SIGTERM (``kill``,
    a job scheduler, systemd) is handled the same way: the same clean-up (workers stopped,
    files closed, no -wal/-shm left) and the one ``interrupted:`` line, exit 143 (128 + 15).
    """
    global _received, _signum
    _received = False
    _signum = int(signal.SIGINT)
    try:
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _on_sigint)
        if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
            signal.signal(signal.SIGTERM, _on_sigint)
    except ValueError:  # not the main thread: leave signals alone
        pass


def _in_finalizer(frame: FrameType | None) -> bool:
    """Whether ``frame`` runs inside an object's ``__del__`` or a ``weakref.finalize`` callback.

    Python swallows an exception raised there ("Exception ignored in ...", a traceback on
    stderr) and goes on: a Ctrl-C that lands while numba's llvmlite frees an object would be
    lost, and the command would run to its end.
    """
    while frame is not None:
        code = frame.f_code
        finalize = code.co_name == "__call__" and code.co_filename.endswith("weakref.py")
        if code.co_name == "__del__" or finalize:
            return True
        frame = frame.f_back
    return False


def _on_sigint(signum: int, frame: FrameType | None) -> None:
    global _received, _signum
    if not _received:  # the first signal names the exit code
        _signum = int(signum)
    _received = True
    if _in_finalizer(frame):
        # Deliver it again a moment later (from a short-lived timer thread: a signal sent from
        # here would re-enter this handler at once), by then after the finalizer has returned.
        import threading

        timer = threading.Timer(_REDELIVER_S, os.kill, (os.getpid(), signum))
        timer.daemon = True
        timer.start()
        return
    raise KeyboardInterrupt


def _note_only(signum: int, frame: FrameType | None) -> None:
    global _received, _signum
    if not _received:
        _signum = int(signum)
    _received = True


def hold() -> None:
    """From now on a Ctrl-C or SIGTERM is only recorded, not raised: the command's work is
    done and its clean-up (atexit: pools, semaphores, files) must not be cut in half."""
    try:
        signal.signal(signal.SIGINT, _note_only)
        signal.signal(signal.SIGTERM, _note_only)
    except ValueError:  # not the main thread
        pass


def exit_code() -> int:
    """The exit code of the interruption: 130 for Ctrl-C (SIGINT), 143 for SIGTERM."""
    return 128 + _signum


def received() -> bool:
    """Whether Ctrl-C was pressed since `watch_ctrl_c`."""
    return _received


def set_note(note: Callable[[], str] | None) -> None:
    """Describe what is kept and how to go on if the command is interrupted now."""
    global _note
    _note = note


def note() -> str:
    """The registered note, or a generic one when the command registered none."""
    if _note is None:
        return "nothing was being recorded"
    try:
        return _note()
    except Exception:  # the note must never turn an interruption into a traceback
        return "finished episodes and runs are kept"
