"""`soaprl reproduce TASK`: re-run a task's studies, write figures and a report.

A task reproduces from TOML experiment configs (its built-in ones, or ``--config``) through
the generic sweep, then writes the generic report or a report of its own
([`soaprl.task.Task.report`][soaprl.task.Task.report]) when its analysis needs more than curves.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import typer

from soaprl.cli import app, emit, err_console, interrupt
from soaprl.errors import SoaprlError
from soaprl.limits import load_toml


def builtin_figures(task: Any, quick: bool) -> dict[str, str]:
    """Figure -> built-in config name of ``task`` (the quick variants with ``quick``)."""
    from soaprl.experiments.config import builtin_config, builtin_config_names

    out = {}
    for name in builtin_config_names(task.name):
        if name.endswith("-quick") != quick:
            continue
        for figure in builtin_config(name, task.name).figure.split(","):
            out[figure.strip()] = name
    return out


def reproduce_configs(task: str, quick: bool, figures: list[str], config_files: list[Path]) -> list[Any]:
    """The experiment configs to run: given files, or the built-in ones of the task (may be [])."""
    from soaprl.experiments.config import builtin_config, load_config
    from soaprl.paths import special_kind
    from soaprl.task import get_task

    spec = get_task(task)
    if spec.source_hash is not None and not config_files:
        # get_task(spec.name) would look the file's name up among registered tasks.
        raise SoaprlError(f"{task}: a task file ships no study of its own; give the experiment "
                          "configs to run with --config X.toml")
    if config_files:
        configs = []
        for path in config_files:
            if path.is_dir():
                raise SoaprlError(f"{path}: is a directory, not a TOML experiment config")
            if special_kind(path):  # read for ever (/dev/zero) or blocking (a FIFO)
                raise SoaprlError(f"{path}: is {special_kind(path)}, not a TOML experiment config")
            # A task file's config may name it by its name or by its path from the config.
            aliases = {spec.name: spec.source} if spec.source_hash is not None else None
            _refuse_other_task_file(path, spec, aliases)
            cfg = load_config(path, task_aliases=aliases)
            if get_task(cfg.task).name != spec.name:
                raise SoaprlError(f"{path}: the config is for task {cfg.task!r}, not {spec.name!r}")
            configs.append(cfg)
        return configs
    known = builtin_figures(spec, quick) if spec.source_hash is None else {}
    if not known:
        return []
    chosen = figures or list(known)
    for f in chosen:
        if f not in known:
            raise SoaprlError(f"unknown figure {f!r} for {spec.name}; choose from {', '.join(known)}")
    names = list(dict.fromkeys(known[f] for f in chosen))  # one config may hold several figures
    return [builtin_config(n, spec.name) for n in names]


def _refuse_other_task_file(path: Path, spec: Any, aliases: dict[str, str] | None) -> None:
    """A config naming a task file other than the command's is refused before it is loaded:
    a task file is code, run only when named on the command line."""
    import tomllib

    from soaprl.experiments.config import config_task, is_task_file_name
    from soaprl.paths import same_file

    try:
        named = config_task(load_toml(path.read_text(encoding="utf-8"), str(path)).get("task"), path,
                            aliases)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return  # load_config says what is wrong with the file
    if not isinstance(named, str) or not is_task_file_name(named):
        return  # a registered task's name: installed code
    if spec.source_hash is None or not same_file(named, spec.source):
        raise SoaprlError(f"{path}: the config names the task file {named}; a task file is code, "
                          "so soaprl runs only the one named on the command line: give it as "
                          "TASK (soaprl reproduce TASK.toml --config ...)")


def reproduce_sweep(configs: list[Any], out: Path, backend: str, address: str | None, workers: int | None,
                    progress: Any = None, recompute: bool = False, figures: list[str] | None = None,
                    quick: bool = False, mark: str | None = None) -> dict:
    """Run the sweep of ``configs`` and write the report (the task's own, if it has one).

    ``mark``: mark ``out`` as that command's own once the executor runs (not before: a bad
    backend leaves no folder behind).
    """
    from soaprl.executors import make_executor
    from soaprl.experiments.report import write_report
    from soaprl.experiments.sweep import run_sweep
    from soaprl.task import get_task

    executor = make_executor(backend, workers=workers, address=address)
    if mark is not None:
        from soaprl.paths import mark_folder

        try:
            mark_folder(out, mark)
        except BaseException:
            executor.close()
            raise
    t0 = time.time()
    stats: dict = {}
    try:
        results = run_sweep(configs, out, executor, progress=progress, stats=stats, recompute=recompute)
    finally:
        executor.close()
    seconds = time.time() - t0
    task = get_task(configs[0].task)
    if task.report is not None:
        summary = task.report(results, out, seconds=seconds, backend=backend, figures=figures or [],
                              stats=stats, quick=quick)
    else:
        title = f"{task.name}: " + "; ".join(f"Fig. {c.figure} ({c.title})" for c in configs)
        summary = write_report(results, out, title=title, seconds=seconds, backend=backend, stats=stats)
    summary["out"] = str(out)
    summary["report"] = str(out / "report.md")
    return summary


@app.command()
def reproduce(
    task: str = typer.Argument(..., metavar="TASK", help="A registered task or a task file."),
    quick: bool = typer.Option(False, help="The quick variant of each figure (about a minute)."),
    figure: list[str] = typer.Option(
        [], metavar="F", help="Only this figure of the task's study (repeatable), e.g. 2 or 4b."
    ),
    config: list[Path] = typer.Option([], metavar="X.toml",
                                      help="Run these TOML experiment configs instead."),
    out: Path = typer.Option(None, metavar="DIR",
                             help="Output directory (default runs/reproduce/TASK[-quick])."),
    backend: str = typer.Option("local", metavar="local|ray", help="local (process pool) or ray."),
    address: str = typer.Option(None, metavar="HOST:PORT", help="Ray cluster address (ray backend)."),
    workers: int = typer.Option(None, metavar="K", help="Worker processes (default: one per core)."),
    force: bool = typer.Option(False, "--force", help="Recompute results of another engine version."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Re-run a task's study with simulated teachers; figures, report.md and numbers."""
    from soaprl.cli.outdir import prune_stale_figures
    from soaprl.cli.progress import ConsoleProgress
    from soaprl.paths import claim_folder
    from soaprl.task import get_task

    if workers is not None and workers < 1:
        raise SoaprlError(f"--workers must be >= 1, got {workers}")
    if backend not in ("local", "ray"):
        raise SoaprlError(f"unknown backend {backend!r}; choose local or ray")
    spec = get_task(task)
    configs = reproduce_configs(task, quick, figure, config)
    out = out or Path("runs") / "reproduce" / (Path(spec.name).stem + ("-quick" if quick else ""))
    from soaprl.paths import check_output_folder

    check_output_folder(out, "the output folder")  # a file, link or device: refused first
    if not configs:
        raise SoaprlError(f"task {spec.name} has no built-in study; give --config X.toml")
    # Before any job: the folder is reproduce's own (or new), and nothing in it is a link.
    claim_folder(out, "reproduce", inputs=config)
    progress = ConsoleProgress()
    interrupt.set_note(lambda: f"{progress.finished} jobs finished now are kept in {out}; resume with "
                               "the same command (stored jobs are skipped)")
    summary = reproduce_sweep(configs, out, backend, address, workers, progress, force,
                              figures=figure, quick=quick, mark="reproduce")
    removed = prune_stale_figures(out)
    if removed:
        err_console.print(f"removed {len(removed)} figure images the report no longer shows")
    err_console.print(f"figures and report: {out}")
    human = (f"{summary['claims_reproduced']} of {summary['claims']} claims reproduced "
             f"in {summary['seconds']:.0f} s\nreport: {out / 'report.md'}")
    emit(summary, as_json, human)
