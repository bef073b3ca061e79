"""``soaprl export RESULTS.db --format csv``: every stored run's curves, one row per episode."""

from __future__ import annotations

import csv
import hashlib

import pytest

import soaprl
from soaprl.cli.main import main as cli_main
from soaprl.curves import COLUMNS
from tests.test_taskfile import BASE, _write


def _cli(argv, capsys):  # noqa: ANN001, ANN202
    with pytest.raises(SystemExit) as done:
        cli_main(argv)
    out = capsys.readouterr()
    return int(done.value.code or 0), out.out, out.err


def test_the_curves_of_every_run_come_out_as_csv(tmp_path, capsys):
    task = str(_write(tmp_path, BASE))
    results = tmp_path / "results.db"
    trained = soaprl.train(task, runs=2, episodes=4, eval_every=2, out=results)
    before = hashlib.sha256(results.read_bytes()).hexdigest()
    code, _, err = _cli(["export", str(results), "--format", "csv", "--out",
                         str(tmp_path / "curves.csv")], capsys)
    assert code == 0, err
    assert hashlib.sha256(results.read_bytes()).hexdigest() == before  # read, never written
    with (tmp_path / "curves.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert len(rows) == 2 * (4 + 3)  # per run: 4 executed episodes, evaluations at 0, 2, 4
    for run in trained.runs:
        mine = [r for r in rows if r["run_key"] == run.key]
        executed = [float(r["env_return"]) for r in mine if r["curve"] == "executed"]
        evals = [float(r["env_return"]) for r in mine if r["curve"] == "eval"]
        assert executed == pytest.approx(run.env_returns.tolist())
        assert evals == pytest.approx(run.eval_env_returns.tolist())
        assert {r["task"] for r in mine} == {task} and {r["reward"] for r in mine} == {"baseline"}
    # An existing file is not replaced; a csv export takes no minari options.
    code, _, err = _cli(["export", str(results), "--format", "csv", "--out",
                         str(tmp_path / "curves.csv")], capsys)
    assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1
    code, _, err = _cli(["export", str(results), "--format", "csv", "--out", str(tmp_path / "b.csv"),
                         "--dataset-id", "x/y-v0"], capsys)
    assert code == 2 and "--dataset-id" in err
