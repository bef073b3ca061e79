"""A Ray cluster of several hosts: the head here, two worker hosts in network and mount namespaces.

Each worker host is a Linux network namespace with its own address on a private /24 used
only between this test's namespaces (veth pairs on a bridge), and its own mount namespace
where an empty folder covers the temp directory, so none of the driver's files (the task
file, its controller module, the experiment config) exist at the driver's paths there.
soaprl itself is installed on all, as on a real cluster. A sweep over a task file runs there;
one worker host's raylet is killed with SIGKILL while it runs a job (the sweep goes on on
the other), then the other's (no node has a CPU: the sweep stops and says so); a rerun runs
only the missing runs, and the numbers equal the local pool's, every run stored once.
"""

from __future__ import annotations

import importlib.util
import os
import secrets
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")


def _missing() -> str | None:
    """What this machine lacks to run the cluster, or None."""
    if not sys.platform.startswith("linux"):
        return "Linux network namespaces"
    if os.geteuid() != 0:
        return "root (to create a network namespace and a veth pair)"
    for tool in ("ip", "unshare", "mount"):
        if shutil.which(tool) is None:
            return f"the {tool!r} command"
    if importlib.util.find_spec("ray") is None:
        return "ray (pip install 'soaprl[ray]')"
    if not RAY.is_file() and shutil.which("ray") is None:
        return "the ray command next to the Python interpreter"
    return None


MISSING = _missing()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.processes(4),  # Ray's raylets, workers and a second host
    pytest.mark.skipif(MISSING is not None, reason=f"the Ray cluster test needs {MISSING}"),
]

SWEEP = """
name = "pendulum-cluster"
task = "{task}"
figure = "c"
title = "a sweep over a task file on worker hosts"
[teaching]
seeds = [0, 1]
max_episodes = [4]
[rl]
runs = 5
episodes = 30
eval_every = 10
[[curves]]
reward = "soap"
[[curves]]
reward = "baseline"
"""


def _sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, text=True)


def _descendants(pid: int) -> list[int]:
    """``pid``'s child processes, their children, ... (read from /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _kill(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


class Cluster:
    """The head in this namespace, worker hosts in namespaces of their own.

    The head's address is on a bridge of this namespace; each worker host is a network
    namespace joined to it by a veth pair, with its own address on the same private /24 (used
    only between this test's namespaces), and a mount namespace of its own where an empty
    folder covers the temp directory. The head runs no jobs (``--num-cpus=0``): the worker
    hosts do.
    """

    def __init__(self, tmp: Path, workers: int, token: str) -> None:
        tag = os.getpid() % 10000
        self.bridge = f"sqbr{tag}"
        self.names = [f"soaprl-w{tag}-{k}" for k in range(workers)]
        self.veths = [(f"sqh{tag}x{k}", f"sqw{tag}x{k}") for k in range(workers)]
        net = f"10.251.{10 + os.getpid() % 240}"
        self.head_ip = f"{net}.1"
        self.worker_ips = [f"{net}.{2 + k}" for k in range(workers)]
        with socket.socket() as s:
            s.bind(("", 0))
            self.port = s.getsockname()[1]
        self.address = f"{self.head_ip}:{self.port}"
        self.tmp = tmp
        self.procs: list[subprocess.Popen] = []
        # A temp dir of the head's own (ray's files, the jobs' task copies): `ray start`
        # records its address there (ray_current_cluster), where a later ray.init() elsewhere
        # on this machine would otherwise find it. Short: ray's socket paths must fit 107 bytes.
        self.ray_tmp = Path(tempfile.mkdtemp(prefix="soaprl-ray-"))
        self.worker_tmps: list[Path] = []
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "TMPDIR": str(self.ray_tmp),
                    # Notice a dead host in about a second, not the default 15 s.
                    "RAY_health_check_period_ms": "500", "RAY_health_check_timeout_ms": "1000",
                    "RAY_health_check_failure_threshold": "2",
                    # Ray >= 2.5x starts clusters with token authentication: every node and the
                    # driver carry the cluster's token (docs/cluster.md).
                    "RAY_AUTH_TOKEN": token}
        self.ray = str(RAY if RAY.is_file() else shutil.which("ray"))

    def start(self) -> None:
        _sh("ip", "link", "add", self.bridge, "type", "bridge")
        _sh("ip", "addr", "add", f"{self.head_ip}/24", "dev", self.bridge)
        _sh("ip", "link", "set", self.bridge, "up")
        common = ["--disable-usage-stats", "--block"]
        self._spawn([self.ray, "start", "--head", f"--node-ip-address={self.head_ip}", f"--port={self.port}",
                     f"--temp-dir={self.ray_tmp}", "--include-dashboard=false", "--num-cpus=0", *common],
                    self.tmp / "head.log")
        self._wait_for_port()
        for k in range(len(self.names)):
            self._start_worker(k, common)
        self._wait_for_nodes(1 + len(self.names))

    def _start_worker(self, k: int, common: list[str]) -> None:
        ns, (a, b), ip = self.names[k], self.veths[k], self.worker_ips[k]
        _sh("ip", "netns", "add", ns)
        _sh("ip", "link", "add", a, "type", "veth", "peer", "name", b)
        _sh("ip", "link", "set", b, "netns", ns)
        _sh("ip", "link", "set", a, "master", self.bridge)
        _sh("ip", "link", "set", a, "up")
        for cmd in (["ip", "addr", "add", f"{ip}/24", "dev", b], ["ip", "link", "set", b, "up"],
                    ["ip", "link", "set", "lo", "up"]):
            _sh("ip", "netns", "exec", ns, *cmd)
        # Its own file system view: empty folders over this test session's temp folders (every
        # file the tests wrote, the driver's task file among them) and the head's Ray folder;
        # its own temp and working directory. soaprl and Python are installed there as here.
        empty = self.tmp / f"worker{k}-empty"  # itself hidden by the last mount, after its use
        empty.mkdir()
        own = Path(tempfile.mkdtemp(prefix=f"soaprl-w{k}-"))
        self.worker_tmps.append(own)
        mounts = " && ".join(f"mount --bind {empty} {h}" for h in (self.ray_tmp, self.tmp.parent))
        inner = (f"{mounts} && cd {own} && exec {self.ray} start --address={self.address} "
                 f"--node-ip-address={ip} --num-cpus=1 --resources='{{\"worker{k}\": 1}}' "
                 + " ".join(common))
        self._spawn(["ip", "netns", "exec", ns, "unshare", "-m", "--propagation", "private",
                     "sh", "-c", inner], self.tmp / f"worker{k}.log", {"TMPDIR": str(own)})

    def _spawn(self, cmd: list[str], log: Path, env: dict[str, str] | None = None) -> None:
        with open(log, "wb") as out:
            self.procs.append(subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                               env={**self.env, **(env or {})}, cwd=self.tmp,
                                               start_new_session=True))

    def _wait_for_port(self, timeout: float = 180) -> None:
        """Until the head's GCS accepts connections (cheaper than asking Ray).

        Generous: the first `ray start` on a fresh machine took over 60 s once, beside the rest
        of the suite starting up; a head that died says so at once, with its log.
        """
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                socket.create_connection((self.head_ip, self.port), timeout=1).close()
                return
            except OSError:
                if self.procs[0].poll() is not None:
                    log = (self.tmp / "head.log").read_text(errors="replace")[-2000:]
                    raise RuntimeError(f"the head exited with {self.procs[0].returncode}:\n{log}") from None
                time.sleep(0.2)
        log = (self.tmp / "head.log").read_text(errors="replace")[-2000:]
        raise RuntimeError(f"the head did not listen on {self.address} in {timeout} s:\n{log}")

    def _wait_for_nodes(self, n: int, timeout: float = 90) -> None:
        probe = ("import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); "
                 "print(sum(1 for x in ray.nodes() if x['Alive']))")
        deadline = time.time() + timeout
        while time.time() < deadline:
            for p in self.procs:
                if p.poll() is not None:
                    logs = [f.read_text(errors="replace")[-2000:] for f in self.tmp.glob("*.log")]
                    raise RuntimeError(f"a ray start exited with {p.returncode}:\n" + "\n".join(logs))
            got = subprocess.run([sys.executable, "-c", probe, self.address], capture_output=True,
                                 text=True, env=self.env, timeout=60)
            if got.returncode == 0 and got.stdout.strip().splitlines()[-1:] == [str(n)]:
                return
            time.sleep(1)
        raise RuntimeError(f"the cluster did not reach {n} nodes in {timeout} s")

    def processes(self, k: int) -> dict[int, str]:
        """Worker host ``k``'s processes (that namespace's only): pid -> name."""
        pids = subprocess.run(["ip", "netns", "pids", self.names[k]], capture_output=True,
                              text=True).stdout.split()
        out = {}
        for pid in pids:
            try:
                out[int(pid)] = Path(f"/proc/{pid}/comm").read_text().strip()
            except OSError:
                continue
        return out

    def raylet(self, k: int) -> int:
        """The pid of worker host ``k``'s raylet."""
        for pid, name in self.processes(k).items():
            if name == "raylet":
                return pid
        raise RuntimeError(f"no raylet in {self.names[k]}")

    def busy(self, k: int) -> bool:
        """Whether a Ray worker process of host ``k`` is running a job now (its process title)."""
        return any(name.startswith("ray::run_packed") for name in self.processes(k).values())

    def stop(self) -> None:
        """End every process this cluster started (by pid), then remove its links and namespaces."""
        for k in range(len(self.names)):
            _kill(list(self.processes(k)))
        for p in self.procs:
            _kill([*_descendants(p.pid), p.pid])
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        for (a, _), ns in zip(self.veths, self.names, strict=True):
            subprocess.run(["ip", "link", "del", a], capture_output=True)
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", self.bridge], capture_output=True)
        for folder in (self.ray_tmp, *self.worker_tmps):
            shutil.rmtree(folder, ignore_errors=True)


def _driver_token() -> str:
    """The cluster's token: the one this machine's Ray uses (``RAY_AUTH_TOKEN``, else
    ~/.ray/auth_token, made here as a bare ``ray.init()`` would make it). One token for the test
    cluster and any local Ray of the suite: Ray keeps the token a process loaded first."""
    if os.environ.get("RAY_AUTH_TOKEN"):
        return os.environ["RAY_AUTH_TOKEN"]
    saved = Path.home() / ".ray" / "auth_token"
    if not (saved.is_file() and saved.read_text().strip()):
        saved.parent.mkdir(mode=0o700, exist_ok=True)
        fd = os.open(saved, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(32))
    return saved.read_text().strip()


@pytest.fixture
def cluster(tmp_path):
    probe = f"soaprl-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"the Ray cluster test needs permission to create network namespaces "
                    f"({made.stderr.strip()})")
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    hosts = Cluster(tmp_path, workers=2, token=_driver_token())
    try:
        hosts.start()
        yield hosts
    finally:
        import ray

        ray.shutdown()
        hosts.stop()


def _numbers(results) -> list[np.ndarray]:
    return [a for r in results for c in r.curves
            for a in (c.steps, c.returns, c.env_returns, c.eval_steps, c.eval_env_returns)]


def _train_rows(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as conn:
            return conn.execute("SELECT COUNT(*) FROM jobs WHERE kind = 'train'").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_a_sweep_on_worker_hosts_survives_one_stops_without_any_and_equals_the_local_pool(
        cluster, tmp_path, monkeypatch):
    import ray

    from soaprl import executors
    from soaprl.errors import SoaprlError
    from soaprl.executors import LocalExecutor, make_executor
    from soaprl.experiments.config import load_config
    from soaprl.experiments.sweep import run_sweep

    # The task file, its controller module and the config exist only here, on the driver.
    project = tmp_path / "project"
    project.mkdir()
    for name in ("pendulum.toml", "controller.py"):
        shutil.copy(ROOT / "examples" / "pendulum" / name, project / name)
    task = project / "pendulum.toml"
    (project / "sweep.toml").write_text(SWEEP.format(task=task))
    cfg = load_config(project / "sweep.toml")
    local = _numbers(run_sweep([cfg], tmp_path / "local", LocalExecutor(1)))

    monkeypatch.setattr(executors, "RAY_IDLE_CHECK_S", 2.0)
    executor = make_executor("ray", address=cluster.address)

    @ray.remote(num_cpus=0)
    def look() -> tuple[str, bool, bool]:
        return ray.util.get_node_ip_address(), os.path.exists(task), os.path.exists(tmp_path)

    seen = ray.get([look.options(resources={f"worker{k}": 1}).remote() for k in range(2)], timeout=60)
    assert seen == [(ip, False, False) for ip in cluster.worker_ips]

    out = tmp_path / "cluster"
    db = out / "results.db"
    killed: list[tuple[int, bool, int]] = []

    def kill_worker_hosts() -> None:
        # Host 0 once the first RL runs are in, while it runs a job; host 1 a few runs later.
        for k, rows in ((0, 2), (1, 5)):
            deadline = time.time() + 120
            while time.time() < deadline and not (_train_rows(db) >= rows and cluster.busy(k)):
                time.sleep(0.02)
            raylet, busy = cluster.raylet(k), cluster.busy(k)
            os.kill(raylet, signal.SIGKILL)
            killed.append((k, busy, _train_rows(db)))

    killer = threading.Thread(target=kill_worker_hosts, daemon=True)
    killer.start()
    stats: dict = {}
    try:
        # After host 0 dies the sweep goes on on host 1; after host 1, no node has a CPU.
        with pytest.raises(SoaprlError, match="jobs wait for a CPU, and no live node of the Ray cluster"):
            run_sweep([cfg], out, executor, stats=stats)
    finally:
        executor.close()
    killer.join(timeout=5)
    assert [(k, busy) for k, busy, _ in killed] == [(0, True), (1, True)], killed
    assert killed[1][2] >= 5 > killed[0][2], "host 1 should have finished runs after host 0 died"
    done = _train_rows(db)
    assert 5 <= done < 10
    # The teaching stages ran on the worker hosts (the head has no CPU); their files came home.
    stages = sorted((out / "teaching").iterdir())
    assert len(stages) == 2 and all((s / "reward-soap.json").is_file() for s in stages)
    # A rerun (here on the local pool) runs only what is missing and gives the same numbers.
    again: dict = {}
    rerun = _numbers(run_sweep([cfg], out, LocalExecutor(1), stats=again))
    assert again["ran"] == 10 - done and again["skipped"] == 2 + done
    for a, b in zip(local, rerun, strict=True):
        np.testing.assert_array_equal(a, b)
    with sqlite3.connect(out / "results.db") as conn:
        rows = dict(conn.execute("SELECT kind, COUNT(*) FROM jobs GROUP BY kind").fetchall())
    assert rows == {"teach": 2, "train": 10}
