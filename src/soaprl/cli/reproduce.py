"""`soaprl reproduce TASK`: re-run the paper's experiments, write figures and a report."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from soaprl.cli import app, emit, err_console
from soaprl.errors import SoaprlError

FIGURES = {"cartpole": ("2", "3a", "3b", "4a", "4b"), "visual-servo": ("6", "7")}


def reproduce_configs(task: str, quick: bool, figures: list[str], config_files: list[Path]):  # noqa: ANN201
    """The experiment configs to run: given files, or the built-in ones of the task."""
    from soaprl.experiments.config import builtin_config, load_config

    if config_files:
        return [load_config(p) for p in config_files]
    if task not in FIGURES:
        raise SoaprlError(f"unknown task {task!r}; choose from {', '.join(FIGURES)}")
    chosen = figures or list(FIGURES[task])
    for f in chosen:
        if f not in FIGURES[task]:
            raise SoaprlError(f"unknown figure {f!r} for {task}; choose from {', '.join(FIGURES[task])}")
    if task == "visual-servo":
        return None
    return [builtin_config(f"cartpole-fig{f}{'-quick' if quick else ''}") for f in chosen]


def reproduce_cartpole(configs, out: Path, backend: str, address: str | None, workers: int | None,
                       show_progress: bool = True) -> dict:  # noqa: ANN001
    """Run the sweep and write the report; returns the summary."""
    from soaprl.executors import make_executor
    from soaprl.experiments.report import write_report
    from soaprl.experiments.sweep import run_sweep

    executor = make_executor(backend, workers=workers, address=address)
    t0 = time.time()
    stats: dict = {}
    try:
        results = run_sweep(configs, out, executor, show_progress=show_progress, stats=stats)
    finally:
        executor.close()
    seconds = time.time() - t0
    summary = write_report(results, out, title="Cart-pole: the paper's experiments (section IV-A)",
                           seconds=seconds, backend=backend, stats=stats)
    summary["out"] = str(out)
    summary["report"] = str(out / "report.md")
    return summary


@app.command()
def reproduce(
    task: str = typer.Argument(..., help="cartpole or visual-servo."),
    quick: bool = typer.Option(False, help="The quick variant of each figure (about a minute)."),
    figure: list[str] = typer.Option(
        [], help="Only this figure (repeatable): 2, 3a, 3b, 4a, 4b (cartpole); 6, 7 (visual-servo)."
    ),
    config: list[Path] = typer.Option([], help="Run these TOML experiment configs instead."),
    out: Path = typer.Option(None, help="Output directory (default runs/reproduce/TASK[-quick])."),
    backend: str = typer.Option("local", help="local (process pool) or ray."),
    address: str = typer.Option(None, help="Ray cluster address (ray backend)."),
    workers: int = typer.Option(None, help="Worker processes (default: one per core)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Re-run the paper's study with simulated teachers; figures, report.md and numbers."""
    if workers is not None and workers < 1:
        raise SoaprlError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise SoaprlError(f"unknown backend {backend!r}; choose local or ray")
    configs = reproduce_configs(task, quick, figure, config)
    out = out or Path("runs") / "reproduce" / (task + ("-quick" if quick else ""))
    if configs is None:
        from soaprl.tasks.visual_servo.experiment import reproduce_visual_servo

        summary = reproduce_visual_servo(out, quick=quick, backend=backend, address=address,
                                         workers=workers, figures=figure)
    else:
        summary = reproduce_cartpole(configs, out, backend, address, workers)
    err_console.print(f"figures and report: {out}")
    human = (f"{summary['claims_reproduced']} of {summary['claims']} claims reproduced "
             f"in {summary['seconds']:.0f} s\nreport: {out / 'report.md'}")
    emit(summary, as_json, human)
