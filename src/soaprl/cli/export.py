"""`soaprl export`: a session's taught episodes as an offline-RL dataset (``--format minari``), or a
results store's learning curves as one CSV table (``--format csv``)."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit
from soaprl.errors import SoaprlError

FORMATS = ("minari", "csv")


@app.command()
def export(
    session: Path = typer.Argument(..., metavar="SESSION.db|RESULTS.db",
                                   help="A finished session file (minari) or a results store (csv)."),
    format: str = typer.Option("minari", "--format", metavar="minari|csv",
                               help="minari: the session as a dataset; csv: every stored RL run's "
                               "executed and evaluated curves, one row per episode (--out FILE)."),
    dataset_id: str = typer.Option(
        None, "--dataset-id", metavar="[NAMESPACE/]NAME-vN", help="Minari dataset id, e.g. "
        "soaprl/cartpole-taught-v0 (minari only)."),
    reward: Path = typer.Option(
        None, "--reward", metavar="REWARD.json",
        help="A learned reward of the session's task: its r(s) become the dataset's rewards "
        "(default: the env's own)."),
    out: Path = typer.Option(
        None, "--out", metavar="DIR",
        help="minari: the datasets root (MINARI_DATASETS_PATH; default: Minari's own, "
        "~/.minari/datasets); csv: the CSV file to write."),
    task: str = typer.Option(
        None, "--task",
        help="The session's task file: needed for a session of a task file (wherever it is now)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Export a finished teaching session (episodes, corrections, preferences) as a dataset."""
    from soaprl.export import export_minari

    if format not in FORMATS:
        raise SoaprlError(f"unknown --format {format!r}; choose from {', '.join(FORMATS)}")
    if format == "csv":
        _export_csv(session, out, dataset_id, reward, task, as_json)
        return
    if dataset_id is None:
        raise SoaprlError("--format minari needs --dataset-id [NAMESPACE/]NAME-vN")
    if out is not None:
        from soaprl.paths import check_output_folder

        check_output_folder(out, "the datasets root (--out)")
    path = export_minari(session, dataset_id, reward=reward, out=out, task=task)
    root = path.parents[len(Path(dataset_id).parts) - 1]
    summary = {"format": format, "dataset_id": dataset_id, "path": str(path), "root": str(root),
               "session": str(session), "rewards": "env" if reward is None else str(reward)}
    emit(summary, as_json,
         f"Minari dataset {dataset_id} -> {path}\nread it with: MINARI_DATASETS_PATH={root} "
         f"python -c \"import minari; print(minari.load_dataset('{dataset_id}'))\"")


def _export_csv(results: Path, out: Path | None, dataset_id: str | None, reward: Path | None,
                task: str | None, as_json: bool) -> None:
    """``--format csv``: the results store's curves (`soaprl.curves`)."""
    from soaprl.curves import write_curves_csv
    from soaprl.paths import check_output

    if out is None:
        raise SoaprlError("--format csv needs --out FILE.csv")
    for flag, value in (("--dataset-id", dataset_id), ("--reward", reward), ("--task", task)):
        if value is not None:
            raise SoaprlError(f"{flag} is a minari export's option, not csv's")
    check_output(out, "CSV file", inputs=(results,), longest=f".{out.name}.part")
    rows = write_curves_csv(results, out)
    emit({"format": "csv", "results": str(results), "out": str(out), "rows": rows}, as_json,
         f"{rows} curve rows of {results} -> {out}")
