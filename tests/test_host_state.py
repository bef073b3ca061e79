"""`cli.main.main()` called in-process leaves its host process as it found it.

Every command runs in one fresh interpreter (so this suite's own state cannot hide a leak),
then the script checks the signal handlers, umask, working directory, environment, warnings
filters and logging handlers, and forks a pool of busy workers that must ``terminate()`` at once: a SIGTERM
handler left behind by the CLI made the forked workers ignore it, and the suite hung.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

SCRIPT = textwrap.dedent('''
    import contextlib, json, logging, multiprocessing, os, signal, sys, time, warnings

    os.umask(0o027)
    from soaprl.cli.main import main

    def state():
        return {
            "handlers": [repr(signal.getsignal(s)) for s in (signal.SIGINT, signal.SIGTERM)],
            "umask": os.umask(0o027),
            "cwd": os.getcwd(),
            "env": sorted(os.environ.items()),
            "warnings": repr(warnings.filters),
            "logging": repr(logging.getLogger().handlers) + str(logging.getLogger().level),
            "stdout": repr(sys.stdout),
        }

    before = state()
    changed = []
    for argv in json.loads(sys.argv[1]):
        with contextlib.suppress(SystemExit):
            main(argv)
        now = state()
        changed += [f"{argv[0] if argv else '(none)'}: {k}" for k in before if now[k] != before[k]]
    ctx = multiprocessing.get_context("fork")
    started = ctx.Queue()

    def busy(_):
        started.put(os.getpid())
        time.sleep(120)

    pool = ctx.Pool(2)
    pool.map_async(busy, range(2))
    for _ in range(2):  # both workers are inside a task (an idle one ends at terminate anyway)
        started.get(timeout=60)
    start = time.monotonic()
    pool.terminate()
    pool.join()
    print(json.dumps({"changed": changed, "terminate_s": time.monotonic() - start}))
''')


def _commands(folder: Path) -> list[list[str]]:
    s, r = str(folder / "s.db"), str(folder / "r.json")
    return [
        [], ["--version"], ["tasks"], ["teach", "--help"],
        ["teach", "cartpole", "--max-episodes", "2", "--session", s],
        ["inspect", s], ["inspect", "--verify", s, "--json"],
        ["learn-reward", s, "--out", r, "--json"],
        ["plot-reward", r, "--out", str(folder / "r.png")],
        ["train", "cartpole", "--reward", r, "--runs", "1", "--episodes", "2", "--workers", "1",
         "--init-policy", s, "--out", str(folder / "res.db")],
        ["export", s, "--dataset-id", "soaprl/cp-v0", "--out", str(folder / "ds")],
        ["reproduce", "no-such-task"], ["demo", "--seed", "-1"],
        ["serve", str(folder / "no-such-study.toml")], ["study", "export", "no-such-study"],
        ["teach", "cartpole", "--max-episodes", "0"],  # bad input: exit 2
        ["no-such-command"],
    ]


@pytest.mark.timeout(600)
def test_in_process_main_leaves_the_host_as_it_found_it(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(_commands(tmp_path))],
                          cwd=tmp_path, capture_output=True, text=True, timeout=540)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["changed"] == [], report
    assert report["terminate_s"] < 1.0, report
    assert (tmp_path / "res.db").is_file() and (tmp_path / "r.png").is_file()  # the commands ran



def test_the_cpu_hog_spins_every_core_and_ends_with_its_deadline(tmp_path: Path) -> None:
    """`.ci/run`'s hog: its spinners are gone when it stops, none is left on the machine."""
    import shutil
    import time

    # A copy under this test's folder: its name tells its spinners from a hog CI runs meanwhile.
    script = tmp_path / "cpu_hog.py"
    shutil.copy(Path(__file__).resolve().parents[1] / "scripts" / "cpu_hog.py", script)
    start = time.monotonic()
    proc = subprocess.run([sys.executable, str(script), "--procs", "2", "--seconds", "1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "2 spinners" in proc.stderr, proc.stderr
    assert time.monotonic() - start >= 1.0  # it spun until its deadline
    hogs = subprocess.run(["pgrep", "-f", str(script)], capture_output=True, text=True)
    assert hogs.stdout.strip() == "", "a spinner outlived the hog"
