"""Fixtures of the study-server tests: a study file and a real server process."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("starlette", reason="the study server needs the 'server' extra")
pytest.importorskip("uvicorn", reason="the study server needs the 'server' extra")
pytest.importorskip("websockets", reason="the study server needs the 'server' extra")

ADMIN = "admin-test-token"
ROOT = Path(__file__).resolve().parents[2]

STUDY = """
[study]
name = "pilot"
title = "Teach the cart-pole"
participants = {participants}
instructions = "Keep the pole up with the arrow keys."
consent = "Your keys and answers are recorded."
completion_code = "SOAP-4711"
nasa_tlx = true

[[task]]
name = "cartpole"
episodes = {episodes}

[[condition]]
name = "fast"
speed = {speed}

[[condition]]
name = "slow"
speed = {speed}
show_reward = false

[[question]]
id = "comments"
text = "Anything else?"
kind = "text"
"""


def free_port() -> int:
    """A free loopback port."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def write_study(folder: Path, participants: int = 2, episodes: int = 3, speed: float = 4.0) -> Path:
    """A study file of the cart-pole."""
    path = folder / "study.toml"
    path.write_text(STUDY.format(participants=participants, episodes=episodes, speed=speed))
    return path


class Server:
    """A ``soaprl serve`` process."""

    def __init__(self, study: Path, root: Path, db: str | None = None,
                 args: list[str] | None = None, nice: int = 0) -> None:
        self.study, self.root, self.db = study, root, db
        self.nice = nice  # run the server at this niceness (a CPU hog then takes its cores)
        self.args = list(args or [])
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def start(self) -> Server:
        env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
        cmd = [sys.executable, "-m", "soaprl", "serve", str(self.study), "--port", str(self.port),
               "--root", str(self.root), "--admin-token", ADMIN]
        if self.db:
            cmd += ["--db", self.db]
        cmd += self.args
        self.log = open(self.root.parent / f"server-{self.port}.log", "a")
        niced = (lambda: os.nice(self.nice)) if self.nice else None
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT,
                                     preexec_fn=niced)
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                urllib.request.urlopen(self.url + "/admin", timeout=1)
            except urllib.error.HTTPError:
                return self  # 403: up
            except OSError:
                if self.proc.poll() is not None:
                    raise RuntimeError(f"server exited: {self.log_text()}") from None
                time.sleep(0.2)
        raise RuntimeError("server did not start")

    def log_text(self) -> str:
        return (self.root.parent / f"server-{self.port}.log").read_text()

    def tokens(self) -> list[str]:
        return [line.rsplit("/", 1)[1] for line in (self.root / "links.txt").read_text().split()]

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()


@pytest.fixture
def server_factory(tmp_path):
    started: list[Server] = []

    def make(study: Path | None = None, db: str | None = None, args: list[str] | None = None,
             **kw) -> Server:
        s = Server(study or write_study(tmp_path, **kw), tmp_path / "studyroot", db, args).start()
        started.append(s)
        return s

    yield make
    for s in started:
        s.stop()


def _pg_bin() -> Path | None:
    for base in sorted(Path("/usr/lib/postgresql").glob("*/bin"), reverse=True):
        if (base / "initdb").exists():
            return base
    return None


@contextlib.contextmanager
def temp_postgres():
    """A throwaway PostgreSQL server (initdb in a temp dir, pg_ctl on a loopback port): its URL.

    Raises LookupError (with what is missing) where PostgreSQL cannot run.
    """
    import shutil
    import tempfile

    bindir = _pg_bin()
    if bindir is None:
        raise LookupError("PostgreSQL is not installed (initdb missing); install it with "
                          "scripts/ci_services.sh")
    # Not under pytest's tmp folder: the postgres user must be able to reach it.
    data = Path(tempfile.mkdtemp(prefix="soaprl-pg-"))
    port = free_port()
    # PostgreSQL refuses to run as root: run it as the postgres user when we are root.
    prefix: list[str] = []
    if os.geteuid() == 0:
        runuser = shutil.which("runuser")
        if runuser is None:
            raise LookupError("PostgreSQL refuses root and runuser is missing")
        prefix = [runuser, "-u", "postgres", "--"]
        shutil.chown(data, "postgres")
        os.chmod(data, 0o700)

    def run(*cmd: str) -> None:
        subprocess.run([*prefix, *cmd], check=True, capture_output=True)

    try:
        run(str(bindir / "initdb"), "-D", str(data), "-U", "soaprl", "--auth=trust", "-E", "UTF8")
        run(str(bindir / "pg_ctl"), "-D", str(data), "-o", f"-p {port} -k {data} -h 127.0.0.1",
            "-l", str(data / "log"), "-w", "start")
        run(str(bindir / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "soaprl", "study")
        yield f"postgresql://soaprl@127.0.0.1:{port}/study"
    finally:
        subprocess.run([*prefix, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "stop"],
                       capture_output=True)
        shutil.rmtree(data, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres_url():
    """A throwaway PostgreSQL for the tests (skipped, saying why, where it cannot run)."""
    try:
        with temp_postgres() as url:
            yield url
    except LookupError as exc:
        pytest.skip(str(exc))
