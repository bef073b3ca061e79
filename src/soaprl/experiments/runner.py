"""Run the jobs a results store lacks, committing each as it finishes (``train`` and ``reproduce``).

A job is ``{"key", "payload", "files"}``: the payload decides its numbers and so its key,
``files`` says where to read and write. The payload's ``kind`` names the function that runs
it: ``teach`` and ``train`` (`soaprl.experiments.jobs`), or a ``module:function`` a task
package provides; workers import that function by name, so one `run_job` serves every
task and the core names no task.

Progress goes to a `Progress` callback; the library prints nothing itself.
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

from soaprl.errors import SoaprlError
from soaprl.executors import Executor
from soaprl.store.results import ResultsStore

_CORE_JOBS = {
    "teach": ("soaprl.experiments.jobs", "run_teaching"),
    "train": ("soaprl.experiments.jobs", "run_train"),
    "train-batch": ("soaprl.experiments.jobs", "run_train_batch"),
}
#: Train jobs of tasks with a batch path go to the executor this many at a time
#: (``SOAPRL_BATCH_SIZE`` overrides it). Not derived from the worker count; a run's numbers do
#: not depend on its batch anyway (each lane computes its own episode), which a test checks.
BATCH_SIZE = 48


def batch_size() -> int:
    """`BATCH_SIZE`, or the whole number in ``SOAPRL_BATCH_SIZE``."""
    text = os.environ.get("SOAPRL_BATCH_SIZE")
    if text is None:
        return BATCH_SIZE
    if not text.isdecimal() or int(text) < 1:
        raise SoaprlError(f"SOAPRL_BATCH_SIZE must be a whole number >= 1, got {text!r}")
    return int(text)
#: How often a runner waiting on another process's claimed jobs looks again.
POLL_S = 1.0


def job_function(kind: str) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """The function that runs jobs of ``kind`` (a core kind or ``module:function``)."""
    if kind in _CORE_JOBS:
        module, name = _CORE_JOBS[kind]
    elif ":" in kind:
        module, name = kind.split(":", 1)
    else:
        raise SoaprlError(f"unknown job kind {kind!r}")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise SoaprlError(f"job kind {kind!r} cannot be loaded: {exc}") from None


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Dispatch on the payload's kind (the one function the executors run)."""
    return job_function(job["payload"]["kind"])(job)


def run_packed_job(packed: dict[str, Any]) -> dict[str, Any]:
    """`run_job` on another host: a job `soaprl.experiments.travel.pack` packed."""
    from soaprl.experiments.travel import run_packed

    return run_packed(packed, run_job)


class Progress(Protocol):
    """What a runner reports: a stage starts, a job finishes, the stage ends."""

    def start(self, what: str, total: int, done_before: int) -> None:
        """``total`` jobs to run for ``what``; ``done_before`` were found finished."""

    def advance(self) -> None:
        """One job finished."""

    def end(self) -> None:
        """The stage is over."""


class JobRunner:
    """Runs jobs missing from ``store`` through ``executor``, claiming them first.

    Jobs another live process has claimed are not computed again: the runner waits for
    their rows (or takes them over when the claim goes stale). ``recompute`` replaces rows
    of another engine version instead of refusing the file.
    """

    def __init__(self, store: ResultsStore, executor: Executor, progress: Progress | None = None,
                 *, recompute: bool = False) -> None:
        self.store = store
        self.executor = executor
        self.progress = progress
        self.recompute = recompute
        self.stats: dict[str, Any] = {"ran": 0, "skipped": 0, "job_seconds": 0.0}
        """Jobs run, jobs found done (or wanted twice), and the seconds the run ones took;
        with a cluster also ``hosts``: the jobs each host ran."""

    def run(self, jobs: list[dict[str, Any]], what: str) -> None:
        """Run every job whose key the store lacks; each is committed as it finishes."""
        wanted = {j["key"]: j for j in jobs}
        stale = self.store.other_engine_keys(set(wanted))
        if stale and not self.recompute:
            raise SoaprlError(
                f"{self.store.path} holds {len(stale)} results of another engine version "
                f"(this one is {self.store.engine_version}); use a fresh results file, or --force "
                "to recompute them")
        done = self.store.done_keys() - stale
        todo = [j for k, j in wanted.items() if k not in done]
        self.stats["skipped"] += len(jobs) - len(todo)
        if self.progress is not None:
            self.progress.start(what, len(todo), len(wanted) - len(todo))
        try:
            while todo:
                mine = set(self.store.claim([j["key"] for j in todo]))
                if stale:
                    mine |= {j["key"] for j in todo if j["key"] in stale}
                batch = [j for j in todo if j["key"] in mine]
                if batch:
                    self._execute(batch, replace=bool(stale))
                done = self.store.done_keys() - stale
                todo = [j for j in todo if j["key"] not in done and j["key"] not in mine]
                if todo:
                    # Another process is computing these: wait for its rows (or a stale claim).
                    time.sleep(POLL_S)
                    now_done = self.store.done_keys()
                    for _ in range(sum(j["key"] in now_done for j in todo)):
                        if self.progress is not None:
                            self.progress.advance()
                    todo = [j for j in todo if j["key"] not in now_done]
        finally:
            if self.progress is not None:
                self.progress.end()

    def _execute(self, batch: list[dict[str, Any]], replace: bool) -> None:
        self.stats["ran"] += len(batch)
        beat = self.store.keep_claims_alive()
        try:
            hosts = self.stats.setdefault("hosts", {}) if getattr(self.executor, "remote", False) else None
            for job, result, seconds in execute_jobs(self.executor, batch, hosts):
                self.stats["job_seconds"] += seconds
                self.store.put(job["key"], job["payload"]["kind"], job["payload"], result, seconds,
                               replace=replace)
                if self.progress is not None:
                    self.progress.advance()
        finally:
            beat.set()
            self.store.release([j["key"] for j in batch])


def execute_jobs(executor: Executor, jobs: list[dict[str, Any]],
                 hosts: dict[str, int] | None = None) -> Iterator[tuple[dict, dict, float]]:
    """Run ``jobs`` through ``executor``; yield (job, result, seconds) as each finishes.

    With an executor whose workers may be other hosts (``executor.remote``), every job
    travels with the files it reads (`soaprl.experiments.travel`); ``hosts``, if given,
    then counts the jobs each host ran.

    Train jobs of tasks with a batch path are sent `BATCH_SIZE` at a time (one call
    computes them all), the rest one by one: every caller, with or without a results store,
    gets the same numbers for the same job.
    """
    start = time.time()
    groups = _calls(jobs)
    calls = [call for call, _ in groups]
    # An executor whose workers may be other hosts gets jobs that carry their files.
    remote = getattr(executor, "remote", False)
    if remote:
        from soaprl.experiments.travel import pack, unpack

        replies = executor.run(run_packed_job, [pack(call) for call in calls])
    else:
        replies = executor.run(run_job, calls)
    for i, out in replies:
        if remote:
            if hosts is not None:
                hosts[out["node"]] = hosts.get(out["node"], 0) + len(groups[i][1])
            out = unpack(out, calls[i])
        members = groups[i][1]
        batched = calls[i]["payload"]["kind"] == "train-batch"
        results = out["results"] if batched else [out]
        seconds = float(out.get("seconds", time.time() - start)) / len(members)
        for job, result in zip(members, results, strict=True):
            yield job, result, seconds


def _batchable(job: dict[str, Any]) -> bool:
    from soaprl.task import get_task

    p = job["payload"]
    if p["kind"] != "train" or p["config"].get("engine", "linear") != "linear":
        return False
    return get_task(p["config"]["task"]).train_batch is not None


def _calls(jobs: list[dict[str, Any]]) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Executor calls for ``jobs``: batchable train jobs `BATCH_SIZE` at a time, the rest
    one by one; each call with the jobs it computes."""
    single = [j for j in jobs if not _batchable(j)]
    many = [j for j in jobs if _batchable(j)]
    out = [({"payload": j["payload"], "files": j["files"]}, [j]) for j in single]
    size = batch_size()
    for k in range(0, len(many), size):
        chunk = many[k:k + size]
        payload = {"kind": "train-batch", "jobs": [j["payload"] for j in chunk]}
        out.append(({"payload": payload, "files": {}}, chunk))
    return out
