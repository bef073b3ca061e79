"""`soaprl export SESSION.db --format minari`: taught episodes as an offline-RL dataset."""

from __future__ import annotations

from pathlib import Path

import typer

from soaprl.cli import app, emit
from soaprl.errors import SoaprlError

FORMATS = ("minari",)


@app.command()
def export(
    session: Path = typer.Argument(..., metavar="SESSION.db", help="A finished session file."),
    format: str = typer.Option("minari", "--format", metavar="minari", help="Dataset format."),
    dataset_id: str = typer.Option(
        ..., "--dataset-id", metavar="[NAMESPACE/]NAME-vN", help="Minari dataset id, e.g. "
        "soaprl/cartpole-taught-v0."),
    reward: Path = typer.Option(
        None, "--reward", metavar="REWARD.json",
        help="A learned reward of the session's task: its r(s) become the dataset's rewards "
        "(default: the env's own)."),
    out: Path = typer.Option(
        None, "--out", metavar="DIR",
        help="Datasets root (MINARI_DATASETS_PATH); default: Minari's own (~/.minari/datasets)."),
    task: str = typer.Option(None, "--task", help="The session's task file, if it moved since."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON summary on stdout."),
) -> None:
    """Export a finished teaching session (episodes, corrections, preferences) as a dataset."""
    from soaprl.export import export_minari

    if format not in FORMATS:
        raise SoaprlError(f"unknown --format {format!r}; choose from {', '.join(FORMATS)}")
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
