"""A Ctrl-C that lands inside an object's finalizer still stops the command (not swallowed)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from soaprl.cli import interrupt


class _SignalsWhileFreed:
    """An object whose ``__del__`` gets the Ctrl-C (as llvmlite's ObjectRef once did)."""

    def __init__(self) -> None:
        self.steps = 0

    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(200):  # Python code after the signal: the handler runs in here
            self.steps += 1
        _SignalsWhileFreed.finished = self.steps


def test_a_ctrl_c_inside_a_finalizer_is_raised_after_it_and_nothing_is_ignored(capfd) -> None:
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        interrupt.watch_ctrl_c()
        assert signal.getsignal(signal.SIGINT) is interrupt._on_sigint
        with pytest.raises(KeyboardInterrupt):
            obj = _SignalsWhileFreed()
            del obj
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:  # delivered again moments after __del__ returns
                pass
        assert _SignalsWhileFreed.finished == 200  # the finalizer ran to its end
        assert interrupt.received() and interrupt.exit_code() == 130
        err = capfd.readouterr().err
        assert "Exception ignored" not in err and "Traceback" not in err, err
    finally:
        signal.signal(signal.SIGINT, before[0])
        signal.signal(signal.SIGTERM, before[1])


def test_the_finalizer_check_sees_del_frames_only() -> None:
    import sys

    seen: list[bool] = []

    class Probe:
        def __del__(self) -> None:
            seen.append(interrupt._in_finalizer(sys._getframe()))

    Probe()
    assert seen == [True]
    assert interrupt._in_finalizer(sys._getframe()) is False
