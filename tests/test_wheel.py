"""The wheel: built from the tracked files, installed into a fresh venv, it runs the CLI.

The wheel is installed without its dependencies, which the fresh venv borrows from the test
environment through a ``.pth`` line (a plain path: the ``.pth`` files there, such as the
editable install's, are not processed). So the test checks what the wheel itself carries
(modules, experiment configs, examples, ``py.typed``, the console script and the task entry
points) in about 10 seconds (75 under the load of other sessions); installing numpy, scipy,
numba, ... from an index as well took about 6 minutes on this machine.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("build") is None or shutil.which("git") is None
    or not (ROOT / ".git").exists(),
    reason="needs the build package (the dev extra) and a git checkout",
)


def _tracked_copy(dest: Path) -> Path:
    # What a clone has: the tracked files (with their working-tree contents), nothing else.
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
                           ).stdout.decode().split("\0")
    for name in filter(None, files):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    return dest


def _run(*args: str | Path, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**env, "OMP_NUM_THREADS": "1"})


def test_the_wheel_installs_into_a_fresh_venv_and_teaches(tmp_path):
    src = _tracked_copy(tmp_path / "src")
    # --skip-dependency-check: setuptools builds wheels itself now; "wheel" need not be installed.
    proc = _run(sys.executable, "-m", "build", "--wheel", "--no-isolation", "--skip-dependency-check",
                "--outdir", tmp_path / "dist", src, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("soaprl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "soaprl/py.typed" in names
    assert any(n.startswith("soaprl/tasks/cartpole/configs/") and n.endswith(".toml") for n in names)
    assert any(n.endswith("data/share/soaprl/examples/pendulum/pendulum.toml") for n in names)
    # The study server's pages are package data (served from the package, not a string).
    assert {"soaprl/server/static/participant.html", "soaprl/server/static/participant.js",
            "soaprl/server/static/admin.html", "soaprl/server/static/admin.js",
            "soaprl/server/static/style.css"} <= set(names)

    venv = tmp_path / "venv"
    proc = _run(sys.executable, "-m", "venv", "--without-pip", venv, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    python = venv / "bin" / "python"
    proc = _run(sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "-q", wheel,
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    site = _run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])",
                cwd=tmp_path).stdout.strip()
    Path(site, "borrowed-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    where = _run(python, "-c", "import soaprl; print(soaprl.__file__)", cwd=tmp_path)
    assert where.stdout.strip().startswith(str(venv)), where.stdout + where.stderr
    soaprl_cmd = venv / "bin" / "soaprl"
    from soaprl._version import __version__

    proc = _run(soaprl_cmd, "--version", cwd=tmp_path)
    assert proc.returncode == 0 and __version__ in proc.stdout, proc.stderr
    proc = _run(soaprl_cmd, "teach", "cartpole", "--teacher", "oracle", "--max-episodes", "2",
                "--session", tmp_path / "s.db", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout)
    assert summary["episodes"] == 2 and (tmp_path / "s.db").is_file()
    # The example task files came with the wheel, under the venv's share/.
    example = venv / "share" / "soaprl" / "examples" / "pendulum" / "pendulum.toml"
    proc = _run(soaprl_cmd, "teach", example, "--teacher", "oracle", "--max-episodes", "1",
                "--session", tmp_path / "p.db", "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
