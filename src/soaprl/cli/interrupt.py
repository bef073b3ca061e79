"""What a command has kept so far, for the one line printed when Ctrl-C stops it.

A long command (teach, train, reproduce, demo) registers a note with :func:`set_note`; when
the user presses Ctrl-C, :func:`soaprl.cli.main.main` prints ``interrupted: <note>`` and exits
130. The note is a callable so it reports the count at the moment of the interruption.
"""

from __future__ import annotations

from collections.abc import Callable

_note: Callable[[], str] | None = None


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
