"""The full small pipeline on both examples, through the commands: teach, learn, inspect, plot, train.

The noisy simulated teacher teaches each example to its green light; SOAP and REIRLp rewards
are learned from the session; ``train`` runs a few RL episodes from the taught policy under it (the
pendulum's on two worker processes, which load the task file themselves).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from soaprl.cli.main import main as cli_main

REPO = Path(__file__).resolve().parents[2]
EXAMPLES = {
    # task file, the taught policy's env return at least, train workers
    "pendulum": (REPO / "examples" / "pendulum" / "pendulum.toml", -450.0, 2),
    "mountain-car": (REPO / "examples" / "mountain_car" / "mountain_car.toml", 85.0, 1),
}


def _run(argv: list[str], capsys) -> dict:  # noqa: ANN001
    with pytest.raises(SystemExit) as done:
        cli_main([*argv, "--json"])
    out = capsys.readouterr()
    assert done.value.code in (0, None), out.err
    return json.loads(out.out)


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_teach_learn_inspect_plot_train(name, tmp_path, monkeypatch, capsys):
    task_file, good_return, workers = EXAMPLES[name]
    monkeypatch.chdir(tmp_path)
    taught = _run(["teach", str(task_file), "--teacher", "noisy", "--seed", "3",
                   "--session", "s.db"], capsys)
    assert taught["solved"] and 2 <= taught["episodes"] <= 40
    assert taught["task"] == name and taught["task_file"] == str(task_file)
    assert taught["returns"][-1] > taught["returns"][0]
    for method in ("soap", "reirlp"):
        learned = _run(["learn-reward", "s.db", "-m", method, "-o", f"{method}.json"], capsys)
        assert learned["task"] == name and learned["method"] == method
    # (REIRLp may find the taught episode within eps of the others: a zero reward, EPIC None.)
    assert learned["epic_to_baseline"] is None or 0 <= learned["epic_to_baseline"] <= 1
    session = _run(["inspect", "s.db"], capsys)
    assert session["task_check"] == "ok" and session["episodes"] == taught["episodes"]
    soap = _run(["inspect", "soap.json", "--task", str(task_file)], capsys)
    assert soap["method"] == "soap" and 0 < soap["epic_to_baseline"] < 1
    plot = _run(["plot-reward", "soap.json", "-o", "soap.png", "--task", str(task_file)], capsys)
    assert Path(plot["out"]).stat().st_size > 1000
    trained = _run(["train", str(task_file), "--reward", "soap.json", "--init-policy", "s.db",
                    "--runs", "2", "--episodes", "6", "--eval-every", "3", "--workers", str(workers),
                    "--out", "results.db"], capsys)
    assert trained["runs"] == 2 and trained["episodes"] == 6
    assert trained["mean_env_return_first"] > -2000  # it ran on the env (pendulum: >= -16.3 / step)
    # The taught policy itself, rolled out by the generic rollout, does the task.
    from soaprl.rl.gym_rollout import GymRollout
    from soaprl.store.sessions import read_session

    rollout = GymRollout(str(task_file))
    out = rollout.run(read_session("s.db").policy_theta.ravel())
    assert out.env_return >= good_return
