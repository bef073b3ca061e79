"""Where the jobs of a sweep run: a local process pool or a Ray cluster, behind one seam.

A job is a top-level function and a JSON-ready payload; it returns a JSON-ready result and
draws all its randomness from seeds in the payload, so the numbers do not depend on which
executor, worker or order ran it.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from soaprl.errors import SoaprlError

JobFn = Callable[[dict[str, Any]], dict[str, Any]]
#: Environment variables that pin BLAS and friends to one thread per worker process.
THREAD_PINS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def pin_threads() -> None:
    """Pin BLAS to one thread (multi-threaded BLAS on small matrices is slower here)."""
    for name in THREAD_PINS:
        os.environ[name] = "1"


class Executor(Protocol):
    """Runs jobs and yields (index, result) as each finishes, in any order."""

    name: str

    def run(self, fn: JobFn, payloads: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Run ``fn`` on every payload."""

    def close(self) -> None:
        """Release workers."""


class LocalExecutor:
    """A process pool on this machine (default: one worker per core)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, workers or os.cpu_count() or 1)
        if workers is not None and workers < 1:
            raise SoaprlError(f"--workers must be >= 1, got {workers}")

    def run(self, fn: JobFn, payloads: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Run in the pool; with one worker, run in this process (no pool overhead)."""
        if self.workers == 1 or len(payloads) <= 1:
            for i, p in enumerate(payloads):
                yield i, fn(p)
            return
        pin_threads()
        with ProcessPoolExecutor(max_workers=self.workers, initializer=pin_threads) as pool:
            # Keep a bounded window in flight so a kill loses little and memory stays flat.
            pending: dict[Future, int] = {}
            todo = iter(enumerate(payloads))
            for i, p in todo:
                pending[pool.submit(fn, p)] = i
                if len(pending) >= 2 * self.workers:
                    break
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    yield i, fut.result()
                    nxt = next(todo, None)
                    if nxt is not None:
                        pending[pool.submit(fn, nxt[1])] = nxt[0]

    def close(self) -> None:
        """Nothing to release (the pool lives only inside :meth:`run`)."""


class RayExecutor:
    """Ray tasks on a cluster at ``address`` or on a local Ray started here."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise SoaprlError("the ray backend needs the 'ray' extra: pip install 'soaprl[ray]'") from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "runtime_env": {"env_vars": {k: "1" for k in THREAD_PINS}},
            }
            if address:
                _check_answers(address)
                kwargs["address"] = address
            else:
                kwargs["num_cpus"] = workers or os.cpu_count() or 1
            try:
                ray.init(**kwargs)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ValueError...
                msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise SoaprlError(f"cannot connect to Ray at {address or 'local'}: {msg}") from None
            self._started = True

    def run(self, fn: JobFn, payloads: Sequence[dict[str, Any]]) -> Iterator[tuple[int, dict[str, Any]]]:
        """Submit every payload as a Ray task and yield results as they arrive."""
        ray = self._ray
        remote = ray.remote(num_cpus=1)(fn)
        refs = {remote.remote(p): i for i, p in enumerate(payloads)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                yield refs.pop(ref), ray.get(ref)

    def close(self) -> None:
        """Shut down a Ray this executor started."""
        if self._started:
            self._ray.shutdown()
            self._started = False


def _check_answers(address: str, timeout: float = 3.0) -> None:
    """Fail fast when a Ray address does not answer (ray.init would retry for minutes)."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise SoaprlError(f"Ray address must be host:port (or ray://host:port, auto), got {address!r}")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as exc:
        raise SoaprlError(f"Ray address {address} does not answer ({exc.strerror or exc})") from None


def make_executor(backend: str, *, workers: int | None = None, address: str | None = None) -> Executor:
    """The executor called ``backend`` (local or ray)."""
    if backend == "local":
        if address:
            raise SoaprlError("--address is for the ray backend")
        return LocalExecutor(workers)
    if backend == "ray":
        return RayExecutor(address, workers)
    raise SoaprlError(f"unknown backend {backend!r}; choose local or ray")
