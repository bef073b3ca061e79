"""Keep every core busy, for running the test suite beside it (`.ci/run`).

One spinning process per core (``--procs`` to choose), each at the default priority, so the
suite gets about half of each core: a test that only passes on an idle CPU fails here. The
spinners end with this script (SIGTERM, SIGINT), with its parent (the shell that started it:
they check every 0.1 s), or after ``--seconds`` (a safety net if both outlive CI).

    python3 scripts/cpu_hog.py --seconds 3600 &
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time


def _spin(parent: int, deadline: float) -> None:
    """Busy-loop until the deadline or until ``parent`` is gone."""
    check = time.monotonic()
    while True:
        now = time.monotonic()
        if now - check > 0.1:
            if os.getppid() != parent or now > deadline:
                os._exit(0)
            check = now


def main(argv: list[str] | None = None) -> int:
    """Start the spinners and wait for them; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--procs", type=int, default=os.cpu_count() or 1,
                        help="spinners (default: one per core)")
    parser.add_argument("--seconds", type=float, default=3600.0, help="stop after this long")
    args = parser.parse_args(argv)
    me, deadline = os.getpid(), time.monotonic() + args.seconds
    watched = os.getppid()
    children: list[int] = []
    for _ in range(max(1, args.procs)):
        pid = os.fork()
        if pid == 0:
            _spin(me, deadline)
        children.append(pid)

    def stop(signum: int, frame: object) -> None:
        for pid in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        sys.exit(0)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"cpu hog: {len(children)} spinners for at most {args.seconds:.0f} s", file=sys.stderr)
    while children:
        if os.getppid() != watched:  # the shell that started us is gone: so are we
            stop(signal.SIGTERM, None)
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            break
        if pid:
            children.remove(pid)
        else:
            time.sleep(0.5)
    return 0


if __name__ == "__main__":
    sys.exit(main())
