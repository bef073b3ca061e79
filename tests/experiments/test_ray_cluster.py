"""A Ray cluster of two hosts: the head here, a worker host in its own network and mount namespace.

The worker host is a Linux network namespace with its own address on a private /30 used only
between this test's two namespaces (a veth pair), and its own mount namespace where an empty
folder covers the temp directory, so none of the driver's files (the task file, its
controller module, the experiment config) exist at the driver's paths there. soaprl itself
is installed on both, as on a real cluster. A sweep over a task file on that cluster must
give the local pool's numbers; the worker host's raylet is killed with SIGKILL mid-sweep and
the sweep must still finish with every run computed exactly once.
"""

from __future__ import annotations

import os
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
    """What this machine lacks to run the two-host cluster, or None."""
    if not sys.platform.startswith("linux"):
        return "Linux network namespaces"
    if os.geteuid() != 0:
        return "root (to create a network namespace and a veth pair)"
    for tool in ("ip", "unshare", "mount"):
        if shutil.which(tool) is None:
            return f"the {tool!r} command"
    try:
        import ray  # noqa: F401
    except ImportError:
        return "ray (pip install 'soaprl[ray]')"
    if not RAY.is_file() and shutil.which("ray") is None:
        return "the ray command next to the Python interpreter"
    probe = f"soaprl-probe-{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"permission to create network namespaces ({made.stderr.strip()})"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


MISSING = _missing()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(MISSING is not None, reason=f"the two-host Ray cluster needs {MISSING}"),
]

SWEEP = """
name = "pendulum-two-hosts"
task = "{task}"
figure = "c"
title = "a sweep over a task file on two hosts"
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


class TwoHosts:
    """The head in this namespace, one worker host in namespace ``ns`` at ``worker_ip``."""

    def __init__(self, tmp: Path) -> None:
        tag = os.getpid() % 10000
        self.ns = f"soaprl-w{tag}"
        self.veth = (f"sqh{tag}", f"sqw{tag}")
        net = 10 + os.getpid() % 240
        self.head_ip, self.worker_ip = f"10.251.{net}.1", f"10.251.{net}.2"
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
        self.env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "TMPDIR": str(self.ray_tmp),
                    # Notice a dead host in about a second, not the default 15 s.
                    "RAY_health_check_period_ms": "500", "RAY_health_check_timeout_ms": "1000",
                    "RAY_health_check_failure_threshold": "2"}

    def start(self) -> None:
        a, b = self.veth
        _sh("ip", "netns", "add", self.ns)
        _sh("ip", "link", "add", a, "type", "veth", "peer", "name", b)
        _sh("ip", "link", "set", b, "netns", self.ns)
        _sh("ip", "addr", "add", f"{self.head_ip}/30", "dev", a)
        _sh("ip", "link", "set", a, "up")
        for cmd in (["ip", "addr", "add", f"{self.worker_ip}/30", "dev", b], ["ip", "link", "set", b, "up"],
                    ["ip", "link", "set", "lo", "up"]):
            _sh("ip", "netns", "exec", self.ns, *cmd)
        ray = str(RAY if RAY.is_file() else shutil.which("ray"))
        common = ["--num-cpus=1", "--disable-usage-stats", "--block"]
        self._spawn([ray, "start", "--head", f"--node-ip-address={self.head_ip}", f"--port={self.port}",
                     f"--temp-dir={self.ray_tmp}", "--include-dashboard=false", *common],
                    self.tmp / "head.log")
        self._wait_for_nodes(1)
        # The worker host: its own network namespace, and its own mount namespace where an
        # empty folder covers the temp directory (and with it every file this test wrote).
        empty = self.tmp / "worker-root"
        empty.mkdir()
        hidden = [tempfile.gettempdir()]
        if not str(self.tmp).startswith(tempfile.gettempdir()):
            hidden.append(str(self.tmp.parents[len(self.tmp.parents) - 2]))
        mounts = " && ".join(f"mount --bind {empty} {h}" for h in hidden)
        inner = (f"{mounts} && cd {tempfile.gettempdir()} && exec {ray} start --address={self.address} "
                 f"--node-ip-address={self.worker_ip} --resources='{{\"worker_host\": 1}}' "
                 + " ".join(common))
        self._spawn(["ip", "netns", "exec", self.ns, "unshare", "-m", "--propagation", "private",
                     "sh", "-c", inner], self.tmp / "worker.log")
        self._wait_for_nodes(2)

    def _spawn(self, cmd: list[str], log: Path) -> None:
        with open(log, "wb") as out:
            self.procs.append(subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=self.env,
                                               cwd=self.tmp, start_new_session=True))

    def _wait_for_nodes(self, n: int, timeout: float = 60) -> None:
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

    def worker_processes(self) -> dict[int, str]:
        """The worker host's processes (that namespace's only): pid -> name."""
        pids = subprocess.run(["ip", "netns", "pids", self.ns], capture_output=True, text=True).stdout.split()
        out = {}
        for pid in pids:
            try:
                out[int(pid)] = Path(f"/proc/{pid}/comm").read_text().strip()
            except OSError:
                continue
        return out

    def worker_raylet(self) -> int:
        """The pid of the worker host's raylet."""
        for pid, name in self.worker_processes().items():
            if name == "raylet":
                return pid
        raise RuntimeError("no raylet in the worker namespace")

    def worker_busy(self) -> bool:
        """Whether a Ray worker process of the worker host is running a job now (its title)."""
        return any(name.startswith("ray::run_packed") for name in self.worker_processes().values())

    def stop(self) -> None:
        """End every process this cluster started (by pid), then remove the namespace."""
        pids = subprocess.run(["ip", "netns", "pids", self.ns], capture_output=True, text=True).stdout.split()
        _kill([int(p) for p in pids])
        for p in self.procs:
            _kill([*_descendants(p.pid), p.pid])
        for p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
        subprocess.run(["ip", "link", "del", self.veth[0]], capture_output=True)
        subprocess.run(["ip", "netns", "del", self.ns], capture_output=True)
        shutil.rmtree(self.ray_tmp, ignore_errors=True)


@pytest.fixture
def cluster(tmp_path):
    hosts = TwoHosts(tmp_path)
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
    try:
        with sqlite3.connect(db, timeout=5) as conn:
            return conn.execute("SELECT COUNT(*) FROM jobs WHERE kind = 'train'").fetchone()[0]
    except sqlite3.Error:
        return 0


def test_a_sweep_on_two_hosts_survives_the_worker_host_and_equals_the_local_pool(cluster, tmp_path):
    import ray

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

    executor = make_executor("ray", address=cluster.address)

    @ray.remote(num_cpus=0, resources={"worker_host": 1})
    def look() -> tuple[str, bool, bool]:
        return ray.util.get_node_ip_address(), os.path.exists(task), os.path.exists(tmp_path)

    assert ray.get(look.remote(), timeout=60) == (cluster.worker_ip, False, False)

    out = tmp_path / "cluster"
    killed: list[int] = []

    def kill_the_worker_host() -> None:
        # Once the first RL runs are in, while the worker host computes another.
        deadline = time.time() + 120
        while time.time() < deadline and not (_train_rows(out / "results.db") >= 2 and cluster.worker_busy()):
            time.sleep(0.02)
        raylet = cluster.worker_raylet()
        busy = cluster.worker_busy()
        os.kill(raylet, signal.SIGKILL)
        killed.append((raylet, busy, _train_rows(out / "results.db")))

    killer = threading.Thread(target=kill_the_worker_host, daemon=True)
    killer.start()
    stats: dict = {}
    try:
        results = run_sweep([cfg], out, executor, stats=stats)
    finally:
        executor.close()
    killer.join(timeout=5)
    assert killed, "the worker host's raylet was never killed"
    (_, busy, rows_then), = killed
    assert busy and rows_then < 10, "the kill should land while the worker host runs a job, mid-sweep"
    jobs = 2 + 2 * 5
    assert stats["ran"] == jobs and stats["skipped"] == 0
    # Both hosts ran jobs (the worker host before it died), the head the rest.
    assert set(stats["hosts"]) == {cluster.head_ip, cluster.worker_ip}, stats["hosts"]
    assert sum(stats["hosts"].values()) == jobs
    for a, b in zip(local, _numbers(results), strict=True):
        np.testing.assert_array_equal(a, b)
    # Each run once in the results store, and the teaching stages' files came home.
    with sqlite3.connect(out / "results.db") as conn:
        rows = dict(conn.execute("SELECT kind, COUNT(*) FROM jobs GROUP BY kind").fetchall())
    assert rows == {"teach": 2, "train": 10}
    for stage in results[0].teaching.values():
        assert (Path(stage["dir"]) / "reward-soap.json").is_file()
    # A rerun (here on the local pool) finds everything done and computes nothing.
    again: dict = {}
    rerun = _numbers(run_sweep([cfg], out, LocalExecutor(1), stats=again))
    assert again["ran"] == 0 and again["skipped"] == jobs
    for a, b in zip(local, rerun, strict=True):
        np.testing.assert_array_equal(a, b)
