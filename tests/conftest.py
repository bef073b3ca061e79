"""Shared fixtures: a scratch directory and a CLI runner that never imports the code under test."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


#: Seconds of `_calibration_work` with a core to itself on the machine the time limits were set on
#: (its CPU time there, which sharing the core does not change: an AMD EPYC Zen 3, CPython 3.11).
_CALIBRATION_REFERENCE_S = 0.075


def _calibration_work() -> float:
    start = time.perf_counter()
    total = 0
    for i in range(1_000_000):
        total += i * i % 7
    return time.perf_counter() - start


_SCALE_KEY = pytest.StashKey[float]()


def machine_scale() -> float:
    """How many times slower than the reference machine this one runs tests now (>= 1).

    Measured once per session: a fixed pure-Python loop (a CPU hog beside the suite halves
    this process's share, and this sees it) and the load average per core; the larger, at most
    10. ``SOAPRL_TEST_TIME_SCALE`` overrides it.
    """
    given = os.environ.get("SOAPRL_TEST_TIME_SCALE")
    if given:
        return max(1.0, float(given))
    measured = min(_calibration_work() for _ in range(3)) / _CALIBRATION_REFERENCE_S
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        load = 0.0
    return min(10.0, max(1.0, measured, load))


#: This session's `machine_scale` (1 until pytest is configured), for timeouts inside tests.
SCALE = 1.0


def pytest_configure(config: pytest.Config) -> None:
    global SCALE
    SCALE = config.stash[_SCALE_KEY] = machine_scale()
    config.addinivalue_line(
        "markers", "processes(n): the test runs n busy processes at once; its time limit grows "
        "by n / cores where n exceeds the cores")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Scale every test's time limit (pytest-timeout's ini ``timeout`` or its own
    ``@pytest.mark.timeout``) to this machine now: a loaded machine is slower, not hung."""
    try:
        default = float(config.getini("timeout") or 0)
    except (ValueError, KeyError):  # pytest-timeout not installed: no limits to scale
        return
    if config.getoption("timeout", None) is not None:
        default = float(config.getoption("timeout"))
    scale = config.stash[_SCALE_KEY]
    cores = os.cpu_count() or 1
    for item in items:
        marker = item.get_closest_marker("timeout")
        base = float(marker.args[0]) if marker and marker.args else default
        if base <= 0:
            continue
        procs = item.get_closest_marker("processes")
        extra = max(1.0, procs.args[0] / cores) if procs and procs.args else 1.0
        item.add_marker(pytest.mark.timeout(round(base * scale * extra, 1)), append=False)


def pytest_report_header(config: pytest.Config) -> str | None:
    scale = config.stash.get(_SCALE_KEY, None)
    return None if scale is None else f"time limits scaled x{scale:.2f} to this machine's load"


def run_cli(*args: str, cwd: Path | None = None, timeout: float = 300, env: dict | None = None):
    """Run ``python -m soaprl ARGS`` in a subprocess; returns the CompletedProcess.

    ``timeout`` is for an idle machine: scaled by this session's `SCALE` (a loaded one is
    slower, not hung)."""
    return subprocess.run(
        [sys.executable, "-m", "soaprl", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout * SCALE,
        env={**os.environ, **(env or {})},
    )


def assert_one_line_error(proc: subprocess.CompletedProcess) -> None:
    """Non-zero exit, one line on stderr starting with 'error:', no traceback."""
    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr


@pytest.fixture
def cli():
    """The :func:`run_cli` helper."""
    return run_cli


@pytest.fixture(autouse=True)
def _host_state_kept():
    """Fail a test that leaves the suite's process changed: signal handlers (a SIGTERM handler
    left installed made forked pool workers ignore ``terminate()`` and the suite hang), umask.
    What it changed is put back first, so the tests after it run as before."""
    import signal

    signals = (signal.SIGINT, signal.SIGTERM)
    handlers = [signal.getsignal(s) for s in signals]
    mask = os.umask(0o022)
    os.umask(mask)
    yield
    now = [signal.getsignal(s) for s in signals]
    for s, handler in zip(signals, handlers, strict=True):
        signal.signal(s, handler)
    leaked = os.umask(mask)
    assert now == handlers, f"the test left signal handlers {now} (were {handlers})"
    assert leaked == mask, f"the test left umask {leaked:o} (was {mask:o})"
