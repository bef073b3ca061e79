"""Processes end with the command: kill -9 of the parent leaves no worker, Ctrl-C says what
is kept in one line and exits 130.

These run real subprocesses (a signal to the whole process group, as a terminal sends it).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from soaprl.experiments.runner import BATCH_SIZE
from soaprl.store.sessions import read_session

pytestmark = [pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc"),
              pytest.mark.processes(3)]  # the command, its workers


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _descendants(root: int) -> set[int]:
    pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    parents = {}
    for pid in pids:
        st = _stat(pid)
        if st is not None:
            parents[pid] = st[1]
    found, frontier = set(), {root}
    while frontier:
        children = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= children
        frontier = children
    return found


def _alive(pids: set[int]) -> set[int]:
    # A zombie has exited; only its parent's wait() (init here) removes it.
    return {pid for pid in pids if (st := _stat(pid)) is not None and st[0] != "Z"}


def _wait_gone(pids: set[int], timeout: float = 5.0) -> None:
    """Until none of ``pids`` is alive or ``timeout`` s passed (the caller asserts which)."""
    deadline = time.time() + timeout
    while _alive(pids) and time.time() < deadline:
        time.sleep(0.1)


def _teach_then_signal(session: Path, cwd: Path, episodes: int, send) -> tuple[subprocess.Popen, str]:  # noqa: ANN001
    """Teach the cart-pole until ``episodes`` episode lines, then ``send(proc)``; (proc, stderr)."""
    proc = _start(["teach", "cartpole", "--teacher", "oracle", "--max-episodes", "60",
                   "--session", str(session)], cwd)
    try:
        seen = 0
        deadline = time.time() + 120
        while seen < episodes and time.time() < deadline:
            seen += proc.stderr.readline().startswith("episode")
        send(proc)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    return proc, err


def _default_sigint() -> None:
    # A shell starts background jobs with SIGINT ignored, and an ignored signal stays ignored
    # across exec: give the command the default a terminal user's process has.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], cwd: Path, flags: tuple[str, ...] = ()) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, *flags, "-m", "soaprl", *args], cwd=cwd, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"}, preexec_fn=_default_sigint,
    )


def _wait_for_workers(proc: subprocess.Popen, n: int, timeout: float = 90.0) -> set[int]:
    deadline = time.time() + timeout
    while time.time() < deadline:
        kids = _descendants(proc.pid)
        workers = {pid for pid in kids if b"multiprocessing" in _cmdline(pid)
                   and b"resource_tracker" not in _cmdline(pid)}
        if len(workers) >= n:
            return kids
        if proc.poll() is not None:
            raise AssertionError(f"exited early: {proc.stderr.read()}")
        time.sleep(0.2)
    raise AssertionError("workers did not start")


def _cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _kill_left(pids: set[int]) -> None:
    for pid in _alive(pids):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass


# Two batches of runs (the runner sends batchable train jobs BATCH_SIZE at a time): two workers.
TRAIN = ["train", "cartpole", "--runs", str(2 * BATCH_SIZE), "--episodes", "50000", "--workers", "2"]


def test_sigkill_of_train_leaves_no_worker_alive(tmp_path):
    proc = _start([*TRAIN, "--out", str(tmp_path / "r.db")], tmp_path)
    kids: set[int] = set()
    try:
        kids = _wait_for_workers(proc, 2)
        time.sleep(0.5)
        kids |= _descendants(proc.pid)  # the resource tracker and both workers
        assert any(b"resource_tracker" in _cmdline(pid) for pid in kids)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        _wait_gone(kids)
        assert not _alive(kids), [_cmdline(pid) for pid in _alive(kids)]
    finally:
        proc.kill()
        proc.wait()
        _kill_left(kids)


def test_ctrl_c_of_train_says_what_is_kept_and_exits_130(tmp_path):
    proc = _start([*TRAIN, "--out", str(tmp_path / "r.db")], tmp_path)
    kids: set[int] = set()
    try:
        kids = _wait_for_workers(proc, 2)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal does on Ctrl-C
        _, err = proc.communicate(timeout=30)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 130, err
        assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
        assert lines[-1].startswith("interrupted: ") and "runs finished now are kept in" in lines[-1], err
        assert sum(ln.startswith("interrupted") for ln in lines) == 1
        _wait_gone(kids)
        assert not _alive(kids)
    finally:
        proc.kill()
        proc.wait()
        _kill_left(kids)


def test_ctrl_c_of_teach_names_the_episodes_kept_and_how_to_resume(tmp_path):
    session = tmp_path / "s.db"
    proc, err = _teach_then_signal(session, tmp_path, 2, lambda p: os.killpg(p.pid, signal.SIGINT))
    assert proc.returncode == 130, err
    last = [ln for ln in err.splitlines() if ln.strip()][-1]
    kept = len(read_session(session).episodes)
    assert kept >= 2
    assert last == (f"interrupted: {kept} episodes kept in {session}; resume with: "
                    f"soaprl teach cartpole --resume {session}"), err
    assert "Traceback" not in err


def test_sigterm_of_train_is_handled_like_ctrl_c(tmp_path):
    # kill PID (a job scheduler, systemd): to the parent alone, not the group.
    proc = _start([*TRAIN, "--out", str(tmp_path / "r.db")], tmp_path)
    kids: set[int] = set()
    try:
        kids = _wait_for_workers(proc, 2)
        time.sleep(0.5)
        kids |= _descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 143, err
        assert "Traceback" not in err and "leaked semaphore" not in err, err
        assert lines[-1].startswith("interrupted: ") and "runs finished now are kept in" in lines[-1], err
        assert sum(ln.startswith("interrupted") for ln in lines) == 1
        _wait_gone(kids)
        assert not _alive(kids)
        assert not list(tmp_path.glob("r.db-*")), "a -wal/-shm left beside the results"
    finally:
        proc.kill()
        proc.wait()
        _kill_left(kids)


def test_sigterm_of_teach_keeps_the_episodes_and_exits_143(tmp_path):
    session = tmp_path / "s.db"
    proc, err = _teach_then_signal(session, tmp_path, 1, lambda p: p.send_signal(signal.SIGTERM))
    assert proc.returncode == 143, err
    last = [ln for ln in err.splitlines() if ln.strip()][-1]
    kept = len(read_session(session).episodes)
    assert kept >= 1 and last.startswith(f"interrupted: {kept} episodes kept in {session}"), err
    assert not list(tmp_path.glob("s.db-*")), "a -wal/-shm left beside the session"


@pytest.mark.parametrize("delay", [0.3, 0.8, 1.5])
def test_ctrl_c_before_the_session_exists_names_no_file(tmp_path, delay):
    # Interrupted while the task is still being built: no session file, and the line says so.
    session = tmp_path / "s.db"
    # -X importtime: a line on stderr as each module is imported. The delay counts from the
    # end of the package's own import (runpy imports it before soaprl's code runs, as a
    # console script does: no handler of soaprl's can exist before), not from the start of
    # the interpreter, which a loaded machine can take seconds to reach.
    proc = _start(["teach", "cartpole", "--teacher", "oracle", "--max-episodes", "60", "--session",
                   str(session)], tmp_path, flags=("-X", "importtime"))
    try:
        for line in proc.stderr:
            if line.rstrip().endswith("| soaprl"):
                break
        time.sleep(delay)  # still importing, or building the task: before the session exists
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
        proc.wait()
    if proc.returncode == 0:
        # On a fast machine with numba's cache warm the oracle teaches it in under 1.5 s: a
        # Ctrl-C after the work is done changes nothing (and never kills the clean-up by SIGINT).
        # stdout is not captured here: the session itself is the evidence.
        assert session.exists() and read_session(session).episodes and "Traceback" not in err, err
        return
    assert proc.returncode == 130 and "Traceback" not in err, err
    last = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("import time:")][-1]
    assert last.startswith("interrupted: "), err
    if not session.exists():
        assert str(session) not in last, err
    assert not list(tmp_path.glob("*-wal")) and not list(tmp_path.glob(".s.db*"))


def test_sigterm_of_reproduce_is_handled_like_ctrl_c(tmp_path):
    out = tmp_path / "out"
    proc = _start(["reproduce", "cartpole", "--quick", "--workers", "2", "--out", str(out)], tmp_path)
    kids: set[int] = set()
    try:
        kids = _wait_for_workers(proc, 2, timeout=180)
        time.sleep(0.5)
        kids |= _descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 143, err
        assert "Traceback" not in err and "leaked semaphore" not in err, err
        assert lines[-1].startswith("interrupted: ") and "jobs finished now are kept in" in lines[-1], err
        _wait_gone(kids)
        assert not _alive(kids)
        assert not list(out.glob("*-wal")) and not list(out.glob("*-shm"))
    finally:
        proc.kill()
        proc.wait()
        _kill_left(kids)
