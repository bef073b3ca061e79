"""Progress on stderr for long work: a live bar on a terminal, plain lines otherwise.

Implements `soaprl.experiments.runner.Progress`. With stderr redirected to a file a
bar would print nothing until the end, so lines are written instead: one when a stage
starts, then at most one every `LINE_EVERY_S` seconds, and one when it ends.
"""

from __future__ import annotations

import time
from typing import Any

from soaprl.cli import err_console

LINE_EVERY_S = 5.0


class ConsoleProgress:
    """A `Progress` that prints to the CLI's stderr console."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled
        self._bar: Any = None
        self._task: Any = None
        self._what = ""
        self._done = 0
        self._total = 0
        self._started = 0.0
        self._last_line = 0.0
        #: Jobs finished over every stage so far (what Ctrl-C reports as kept).
        self.finished = 0

    def start(self, what: str, total: int, done_before: int) -> None:
        """A stage of ``total`` jobs begins."""
        self._what, self._done, self._total = what, 0, total
        self._started = self._last_line = time.monotonic()
        if not self.enabled or total == 0:
            if self.enabled and done_before:
                err_console.print(f"{what}: all {done_before} already done")
            return
        if err_console.is_terminal:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                console=err_console, transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task(f"{what} ({done_before} done before)", total=total)
        else:
            err_console.print(f"{what}: {total} to run ({done_before} done before)")

    def advance(self) -> None:
        """One job finished."""
        self._done += 1
        self.finished += 1
        if self._bar is not None:
            self._bar.advance(self._task)
        elif self.enabled and time.monotonic() - self._last_line >= LINE_EVERY_S:
            self._last_line = time.monotonic()
            err_console.print(f"{self._what}: {self._done}/{self._total} done "
                              f"({time.monotonic() - self._started:.0f} s)")

    def end(self) -> None:
        """The stage is over."""
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        elif self.enabled and self._total:
            err_console.print(f"{self._what}: {self._done}/{self._total} done "
                              f"in {time.monotonic() - self._started:.0f} s")
