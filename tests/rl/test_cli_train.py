"""`soaprl train`: JSON summary, resumable results, policy reuse, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.policy import LinearPolicy
from soaprl.tasks.cartpole.features import cartpole_policy_features, cartpole_reward_features
from tests.conftest import assert_one_line_error
from tests.rl.helpers import lqr_theta

SMALL = ("--episodes", "30", "--eval-every", "10", "--workers", "1")


def test_train_writes_results_and_skips_finished_runs(cli, tmp_path: Path) -> None:  # noqa: ANN001
    out = tmp_path / "res.db"
    reward = tmp_path / "reward.json"
    LinearReward(cartpole_reward_features(), np.ones(256), "cartpole", method="soap").save(reward)
    args = ("train", "cartpole", "--reward", str(reward), "--scenario", "heavy-cart",
            "--runs", "2", *SMALL, "--out", str(out), "--json")
    proc = cli(*args)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["runs"] == 2 and summary["skipped"] == 0 and summary["reward"] == "soap"
    assert summary["scenario"] == "heavy-cart" and summary["out"] == str(out)
    again = json.loads(cli(*args[:-1], "--json").stdout)
    assert again["skipped"] == 2 and again["mean_steps_last"] == summary["mean_steps_last"]
    assert summary["window"] == 7


def test_train_reuses_a_taught_policy(cli, tmp_path: Path) -> None:  # noqa: ANN001
    policy = tmp_path / "policy.json"
    LinearPolicy(cartpole_policy_features(), lqr_theta()).save(policy)
    proc = cli("train", "cartpole", "--init-policy", str(policy), "--runs", "1", *SMALL,
               "--out", str(tmp_path / "r.db"), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["init_policy"] == str(policy)


def test_train_reuses_a_session_policy(cli, tmp_path: Path) -> None:  # noqa: ANN001
    teaching = pytest.importorskip("soaprl.teaching")
    session = tmp_path / "s.db"
    teaching.teach(teaching.TeachConfig(teacher="oracle", seed=0, max_episodes=3), session)
    proc = cli("train", "cartpole", "--init-policy", str(session), "--runs", "1", *SMALL,
               "--out", str(tmp_path / "r.db"), "--json")
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    "case", ["scenario", "task-reward", "runs0", "unwritable", "method", "policy-spec"]
)
def test_bad_input_is_one_line(cli, tmp_path: Path, case: str) -> None:  # noqa: ANN001
    args = ["train", "cartpole", "--runs", "1", *SMALL, "--out", str(tmp_path / "r.db")]
    if case == "scenario":
        args += ["--scenario", "moon"]
    elif case == "task-reward":
        other = RBFSpec.grid((0, 1), (-1.0, -1.0), (1.0, 1.0), (3, 3), 4)
        path = tmp_path / "vs.json"
        LinearReward(other, np.ones(9), "visual-servo").save(path)
        args += ["--reward", str(path)]
    elif case == "runs0":
        args[args.index("--runs") + 1] = "0"
    elif case == "unwritable":
        blocker = tmp_path / "file"
        blocker.write_text("x")
        args[args.index("--out") + 1] = str(blocker / "r.db")
    elif case == "method":
        args += ["--method", "sgd"]
    elif case == "policy-spec":
        path = tmp_path / "p.json"
        LinearPolicy(RBFSpec.grid((2,), (-0.2,), (0.2,), (5,), 4)).save(path)
        args += ["--init-policy", str(path)]
    proc = cli(*args)
    assert_one_line_error(proc)
    assert not (tmp_path / "r.db").exists()  # validated before anything is written
