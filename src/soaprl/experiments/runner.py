"""Run the jobs a results file lacks, committing each as it finishes (every reproduction).

A job is ``{"key", "payload", "files"}``: the payload decides its numbers and so its key,
``files`` says where to read and write. The payload's ``kind`` names the function that runs
it; workers import that function by name, so one top-level :func:`run_job` serves every task.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

from soaprl.executors import Executor
from soaprl.experiments.store import SweepStore

_JOB_FUNCTIONS = {
    "teach": ("soaprl.experiments.jobs", "run_teaching"),
    "train": ("soaprl.experiments.jobs", "run_train"),
    "vs-teach": ("soaprl.tasks.visual_servo.experiment", "run_teaching"),
    "vs-train": ("soaprl.tasks.visual_servo.experiment", "run_train"),
    "train-visual-servo": ("soaprl.tasks.visual_servo.experiment", "run_train_given_reward"),
}


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Dispatch on the payload's kind (the one function the executors run)."""
    kind = job["payload"]["kind"]
    if kind not in _JOB_FUNCTIONS:
        raise ValueError(f"unknown job kind {kind!r}")
    module, name = _JOB_FUNCTIONS[kind]
    return getattr(importlib.import_module(module), name)(job)


class JobRunner:
    """Runs jobs missing from ``store`` through ``executor`` with a progress bar."""

    def __init__(self, store: SweepStore, executor: Executor, show_progress: bool) -> None:
        self.store = store
        self.executor = executor
        self.show_progress = show_progress
        self.stats = {"ran": 0, "skipped": 0, "job_seconds": 0.0}
        """Jobs run, jobs found done (or wanted twice), and the seconds the run ones took."""

    def run(self, jobs: list[dict[str, Any]], what: str) -> None:
        """Run every job whose key the store lacks; each is committed as it finishes."""
        done = self.store.done_keys()
        # Drop duplicates (the same run wanted by two figures) before executing.
        unique = list({j["key"]: j for j in jobs if j["key"] not in done}.values())
        self.stats["skipped"] += len({j["key"] for j in jobs}) - len(unique)
        self.stats["ran"] += len(unique)
        if not unique:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        from soaprl.cli import err_console

        with Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
            console=err_console, disable=not self.show_progress, transient=False,
        ) as bar:
            task = bar.add_task(f"{what} ({len(done & {j['key'] for j in jobs})} done before)",
                                total=len(unique))
            start = time.time()
            calls = [{"payload": j["payload"], "files": j["files"]} for j in unique]
            for i, result in self.executor.run(run_job, calls):
                job = unique[i]
                seconds = float(result.get("seconds", time.time() - start))
                self.stats["job_seconds"] += seconds
                self.store.put(job["key"], job["payload"]["kind"], job["payload"], result, seconds)
                bar.advance(task)
