"""Where independent jobs run: a local process pool or a Ray cluster, behind one seam.

A job is a top-level function (or a partial of one) and a picklable payload; it returns a result and
draws all its randomness from seeds in the payload, so the numbers do not depend on which
executor, worker or order ran it.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.context import SpawnContext, SpawnProcess
from typing import Any, Protocol

from soaprl.errors import SoaprlError

JobFn = Callable[[Any], Any]
#: Environment variables that pin BLAS and numba to one thread per worker process.
THREAD_PINS = (
    "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)


def pin_threads() -> dict[str, str | None]:
    """Set every `THREAD_PINS` variable to 1; returns the old values for restoring.

    Multi-threaded BLAS on small matrices was 5x slower here, and many single-threaded
    workers are what fills the cores.
    """
    old = {name: os.environ.get(name) for name in THREAD_PINS}
    for name in THREAD_PINS:
        os.environ[name] = "1"
    return old


def restore_threads(old: dict[str, str | None]) -> None:
    """Undo `pin_threads`."""
    for name, value in old.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


def cap_workers(workers: int | None, jobs: int) -> int:
    """Worker processes for ``jobs`` jobs: the request (default: one per core), at most one per
    job and at most one per core (more processes than cores only add start-up and memory)."""
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise SoaprlError(f"--workers must be >= 1, got {workers}")
    cores = os.cpu_count() or 1
    return max(1, min(workers or cores, cores, max(1, jobs)))


def _worker_init(parent: int) -> None:
    """Set up a pool worker: it dies with its parent and leaves Ctrl-C to the parent.

    A parent killed with SIGKILL runs no clean-up, so each worker asks the kernel for a
    parent-death signal (Linux prctl PR_SET_PDEATHSIG) and, where that is not available,
    watches its parent from a thread. The resource tracker exits once every worker, and so
    every holder of its pipe, is gone. Ctrl-C reaches the whole process group; the parent
    alone handles it (it stops the pool and says what is kept), the workers ignore it.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if not _set_parent_death_signal():
        _watch_parent(parent)
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)


def _set_parent_death_signal() -> bool:
    """Ask Linux to SIGKILL this process when its parent dies; False where unavailable."""
    import sys

    if not sys.platform.startswith("linux"):
        return False
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        return libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int, every_s: float = 0.5) -> None:
    """A daemon thread that ends this process once its parent is gone."""
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="soaprl-parent-watch", daemon=True).start()


class _QuietStart(SpawnProcess):
    """A spawned worker that starts with Ctrl-C ignored.

    `_worker_init` ignores it too, but only once the new interpreter has imported its way
    there; a Ctrl-C that reached the process group before (a loaded machine takes seconds)
    printed a worker's KeyboardInterrupt traceback beside the one ``interrupted:`` line. An
    ignored signal stays ignored across exec, so the parent ignores it for the instant it
    starts each worker. (A module-level class: spawn pickles the process object.)
    """

    @staticmethod
    def _Popen(process_obj: Any) -> Any:  # noqa: N802 (multiprocessing's name)
        import signal

        try:
            old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread: the initializer's ignore must do
            return SpawnProcess._Popen(process_obj)
        try:
            return SpawnProcess._Popen(process_obj)
        finally:
            signal.signal(signal.SIGINT, old)


class _SpawnContext(SpawnContext):
    """The spawn start method, with `_QuietStart` workers."""

    Process = _QuietStart


def _spawn_context() -> SpawnContext:
    return _SpawnContext()


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """End the workers now (an interruption): waiting for running jobs could take minutes."""
    processes = getattr(pool, "_processes", None) or {}
    for proc in list(processes.values()):
        try:
            proc.terminate()
        except (OSError, AttributeError):
            pass
    pool.shutdown(wait=True, cancel_futures=True)


def _worker_died(index: int, payloads: Sequence[Any], finished: int) -> SoaprlError:
    """One line for a pool whose worker process died (killed, ``os._exit``, out of memory)."""
    payload = payloads[index]
    inner = payload.get("payload", payload) if isinstance(payload, dict) else None
    kind = f" ({inner['kind']})" if isinstance(inner, dict) and isinstance(inner.get("kind"), str) else ""
    return SoaprlError(
        f"a worker process died while running job {index + 1} of {len(payloads)}{kind} (killed by "
        f"a signal, out of memory, or the job's code ended its process); the {finished} job(s) "
        "finished before are kept: run the same command again to finish the rest")


class Executor(Protocol):
    """Runs jobs and yields (index, result) as each finishes, in any order."""

    name: str
    remote: bool
    """Whether its workers may be other hosts (then jobs carry the files they read)."""

    def run(self, fn: JobFn, payloads: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Run ``fn`` on every payload."""

    def close(self) -> None:
        """Release workers."""


class LocalExecutor:
    """A process pool on this machine (default: one worker per core)."""

    name = "local"
    remote = False

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and workers < 1:
            raise SoaprlError(f"--workers must be >= 1, got {workers}")
        self.workers = max(1, workers or os.cpu_count() or 1)

    def run(self, fn: JobFn, payloads: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Run in the pool; with one worker, run in this process, in order.

        Workers are spawned, not forked: the thread variables must be set before numpy is
        imported there, and forking a process with live threads is unsafe. A bounded window
        of jobs is in flight, so an interruption loses only those and memory stays flat.
        """
        if self.workers == 1 or len(payloads) <= 1:
            for i, p in enumerate(payloads):
                yield i, fn(p)
            return

        old = pin_threads()
        try:
            ctx = _spawn_context()
            with ProcessPoolExecutor(max_workers=min(self.workers, len(payloads)), mp_context=ctx,
                                     initializer=_worker_init, initargs=(os.getpid(),)) as pool:
                pending: dict[Future, int] = {}
                todo = iter(enumerate(payloads))
                for i, p in todo:
                    pending[pool.submit(fn, p)] = i
                    if len(pending) >= 2 * self.workers:
                        break
                finished = 0
                try:
                    while pending:
                        done, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in done:
                            i = pending.pop(fut)
                            try:
                                result = fut.result()
                            except BrokenProcessPool:
                                raise _worker_died(i, payloads, finished) from None
                            finished += 1
                            yield i, result
                            nxt = next(todo, None)
                            if nxt is not None:
                                pending[pool.submit(fn, nxt[1])] = nxt[0]
                except BaseException:
                    for fut in pending:
                        fut.cancel()
                    _stop_pool(pool)
                    raise
        finally:
            restore_threads(old)

    def close(self) -> None:
        """Nothing to release (the pool lives only inside `run`)."""


class RayExecutor:
    """Ray tasks on a cluster at ``address`` or on a local Ray started here.

    A task whose worker or host dies (a raylet killed, a machine lost) is run again
    elsewhere up to `RAY_TASK_RETRIES` times; a job that still fails ends the run with
    a one-line [`SoaprlError`][soaprl.errors.SoaprlError], and the jobs finished before are kept.
    """

    name = "ray"
    remote = True

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise SoaprlError("the ray backend needs the 'ray' extra: pip install 'soaprl[ray]'") from None
        self._ray = ray
        self._started = False
        #: The signal handlers before ray.init, which installs its own: put back at close().
        self._handlers = _signal_handlers()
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
                # "local": a Ray of its own, never a cluster that `ray start` left on this host.
                kwargs["address"] = "local"
                kwargs["num_cpus"] = workers or os.cpu_count() or 1
            try:
                ray.init(**kwargs)
            except Exception as exc:  # ray raises ConnectionError, RuntimeError, ValueError...
                # A failed init may have installed Ray's handlers and started processes.
                ray.shutdown()
                _restore_signal_handlers(self._handlers)
                msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                raise SoaprlError(f"cannot connect to Ray at {address or 'local'}: {msg}") from None
            self._started = True

    def run(self, fn: JobFn, payloads: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        """Submit every payload as a Ray task and yield results as they arrive."""
        ray = self._ray
        # retry_exceptions stays off: a job's own error is deterministic, a retry would repeat it.
        remote = ray.remote(num_cpus=1, max_retries=RAY_TASK_RETRIES)(fn)
        refs = {remote.remote(p): i for i, p in enumerate(payloads)}
        cpus = [float(ray.cluster_resources().get("CPU", 0))]
        try:
            while refs:
                done, _ = ray.wait(list(refs), num_returns=1, timeout=RAY_IDLE_CHECK_S)
                if not done:
                    self._check_some_node_can_run(len(refs), cpus)
                for ref in done:
                    i = refs.pop(ref)
                    yield i, _ray_result(ray, ref, i)
        finally:
            for ref in refs:  # interrupted: do not leave the cluster busy with our jobs
                ray.cancel(ref, force=True)

    def _check_some_node_can_run(self, waiting: int, cpu_history: list[float]) -> None:
        """Nothing finished for a while: fail if the cluster lost every CPU it had (Ray would
        wait forever). Two checks in a row, so a worker host that restarts is waited for; a
        cluster that never had a CPU (an autoscaler yet to start its workers) is waited for."""
        cpus = float(self._ray.cluster_resources().get("CPU", 0))
        cpu_history.append(cpus)
        if max(cpu_history) > 0 and cpu_history[-2:] == [0.0, 0.0]:
            raise SoaprlError(
                f"{waiting} jobs wait for a CPU, and no live node of the Ray cluster has one (its "
                "worker hosts are gone); the jobs finished before are kept: start a worker host "
                "(ray start --address=...) and run the same command again")

    def close(self) -> None:
        """Shut down a Ray this executor started."""
        if self._started:
            self._ray.shutdown()
            self._started = False
            _restore_signal_handlers(self._handlers)


def _signal_handlers() -> dict[int, Any]:
    import signal

    return {int(s): signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore_signal_handlers(handlers: dict[int, Any]) -> None:
    """Put back handlers Ray replaced (a host forking after it would hand them to children)."""
    import signal

    for signum, handler in handlers.items():
        if handler is not None and signal.getsignal(signum) is not handler:
            try:
                signal.signal(signum, handler)
            except (ValueError, OSError):  # not the main thread
                pass


#: How many times Ray runs a task again after its worker process or host died.
RAY_TASK_RETRIES = 3
#: Seconds without a finished job after which the Ray executor checks that a live node has a CPU.
RAY_IDLE_CHECK_S = 30.0


def _ray_result(ray: Any, ref: Any, index: int) -> Any:
    """``ray.get(ref)``; a job's own exception re-raised as itself, a lost worker as one line."""
    from ray import exceptions as rex

    try:
        return ray.get(ref)
    except rex.RayTaskError as exc:
        raise exc.as_instanceof_cause() from None
    except rex.RayError as exc:  # WorkerCrashedError, NodeDiedError, ObjectLostError, ...
        text = str(exc).strip().splitlines()
        raise SoaprlError(
            f"job {index} was lost on the Ray cluster after {RAY_TASK_RETRIES} retries "
            f"({type(exc).__name__}: {text[0] if text else ''}); the jobs finished before are kept: "
            "run the same command again to finish") from None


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
