"""Opening one SQLite file from many processes at once."""

from __future__ import annotations

import multiprocessing
import sqlite3
from pathlib import Path

import pytest

from soaprl.store.results import ResultsStore
from soaprl.store.sqlite import retry_busy


def test_retry_busy_retries_locked_and_passes_other_errors() -> None:
    calls = []

    def flaky() -> str:
        calls.append(1)
        if len(calls) < 3:
            raise sqlite3.OperationalError("database is locked")
        return "ok"

    assert retry_busy(flaky, timeout_s=5) == "ok" and len(calls) == 3

    def broken() -> None:
        calls.append(1)
        raise sqlite3.OperationalError("no such table: x")

    calls.clear()
    with pytest.raises(sqlite3.OperationalError, match="no such table"):
        retry_busy(broken, timeout_s=5)
    assert len(calls) == 1


def test_retry_busy_gives_up_at_the_deadline() -> None:
    def locked() -> None:
        raise sqlite3.OperationalError("database is locked")

    with pytest.raises(sqlite3.OperationalError, match="locked"):
        retry_busy(locked, timeout_s=0.05)


def _open(path: str, kind: str) -> str:
    try:
        ResultsStore(path).close()
    except Exception as exc:  # reported back to the parent, which asserts none happened
        return str(exc)
    return ""


@pytest.mark.processes(4)
def test_many_processes_create_one_file_at_once(tmp_path: Path) -> None:
    kind = "results"
    # Four processes race to create and switch each fresh file to WAL; before the retry,
    # about one race in 500 ended in "database is locked".
    # Spawned, not forked: this suite's process has run threads (and Ray) by now, and a forked
    # child of such a process can inherit a held lock or a signal handler that ignores
    # terminate() (the suite once hung here for 597 s).
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(4) as pool:
        errors = pool.starmap(
            _open, [(str(tmp_path / f"{trial}.db"), kind) for trial in range(40) for _ in range(4)],
            chunksize=1,
        )
    assert [e for e in errors if e] == []
