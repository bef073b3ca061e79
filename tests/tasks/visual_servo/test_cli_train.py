"""`soaprl train visual-servo`: learned and baseline rewards on the locked arm, resumable, errors."""

import json

from tests.conftest import assert_one_line_error


def test_train_visual_servo_with_a_taught_reward(cli, tmp_path):
    session = tmp_path / "vs.db"
    taught = cli("teach", "visual-servo", "--teacher", "oracle", "--session", str(session), "--json")
    assert taught.returncode == 0, taught.stderr
    reward = json.loads(taught.stdout)["reward"]
    out = tmp_path / "vs-results.db"
    args = ("train", "visual-servo", "--reward", reward, "--runs", "2", "--episodes", "40",
            "--workers", "2", "--out", str(out), "--json")
    first = cli(*args)
    assert first.returncode == 0, first.stderr
    summary = json.loads(first.stdout)
    assert summary["reward"] == "soap" and summary["skipped"] == 0
    assert summary["mean_env_return_last"] > summary["mean_env_return_first"]
    again = json.loads(cli(*args).stdout)
    assert again["skipped"] == 2
    assert again["mean_env_return_last"] == summary["mean_env_return_last"]
    # The same reward is refused for the cart-pole, and bad scenarios are named.
    assert_one_line_error(cli("train", "cartpole", "--reward", reward, "--runs", "1", "--out",
                              str(tmp_path / "c.db")))
    assert_one_line_error(cli("train", "visual-servo", "--scenario", "heavy-pole"))
    assert_one_line_error(cli("train", "visual-servo", "--runs", "0"))
