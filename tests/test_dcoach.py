"""D-COACH: a neural policy taught by corrections, saved in the session without pickle, read
back, a reward learned from its session, and its network the SB3 actor's start."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

import soaprl  # noqa: E402
from soaprl.neural import DCoach, DCoachConfig, MLPArch, MLPPolicy  # noqa: E402
from soaprl.store.sessions import read_session  # noqa: E402
from tests.test_taskfile import BASE, _write  # noqa: E402


def test_a_correction_moves_the_action_toward_its_target_and_theta_round_trips():
    arch = MLPArch(3, 2, (16, 16))
    policy = MLPPolicy(arch, seed=1)
    again = MLPPolicy(arch, policy.theta, seed=7)
    s = np.array([0.2, -0.5, 1.0])
    np.testing.assert_array_equal(again.predict(s), policy.predict(s))
    assert policy.theta.size == arch.n_params
    coach = DCoach(policy, DCoachConfig(error_magnitude=0.3, learning_rate=0.01))
    before = policy.predict(s)
    for _ in range(20):
        coach.step(s, np.array([1, -1], dtype=np.int8))
    after = policy.predict(s)
    assert after[0] > before[0] + 0.1 and after[1] < before[1] - 0.1


def test_taught_read_back_rewarded_and_handed_to_sac(tmp_path):
    pytest.importorskip("stable_baselines3")
    task = str(_write(tmp_path, BASE))
    r = soaprl.teach(task, teacher="oracle", session=tmp_path / "s.db", max_episodes=3,
                     policy="mlp", neural={"hidden": [16, 16]})
    session = read_session(tmp_path / "s.db")
    arch = MLPArch.from_dict(session.config["policy_arch"])
    assert arch.hidden == (16, 16) and session.config["coach_resolved"]["learner"] == "d-coach"
    back = MLPPolicy(arch, session.policy_theta)
    s = session.episodes[-1].states[5]
    np.testing.assert_array_equal(back.predict(s), r.policy.predict(s))
    reward = soaprl.learn_reward(session, method="bt", task=task)
    assert reward.w.shape == (45,)
    with pytest.raises(soaprl.SoaprlError, match="sb3"):
        soaprl.train(task, init_policy=tmp_path / "s.db", episodes=2)
    trained = soaprl.train(task, init_policy=tmp_path / "s.db", engine="sb3-sac", episodes=2,
                           eval_every=1, options={"learning_starts": 1000})
    # The first evaluation is the taught network itself (float32 in the actor).
    assert trained.runs[0].eval_env_returns[0] == pytest.approx(r.alone.returns[0], rel=1e-3)


def test_teach_policy_mlp_on_the_command_line(tmp_path, capsys, monkeypatch):
    import json

    from soaprl.cli.main import main as cli_main

    monkeypatch.chdir(tmp_path)
    task = str(_write(tmp_path, BASE))
    with pytest.raises(SystemExit) as done:
        cli_main(["teach", task, "--policy", "mlp", "--teacher", "oracle", "--max-episodes", "2",
                  "--session", "s.db", "--error-magnitude", "0.2", "--json"])
    assert done.value.code in (0, None)
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    assert read_session(tmp_path / "s.db").config["coach_resolved"]["error_magnitude"] == 0.2
    for bad in (["--policy", "tree"], ["--policy", "mlp", "--step-rule", "normalized"]):
        with pytest.raises(SystemExit) as done:
            cli_main(["teach", task, "--session", "t.db", *bad])
        err = capsys.readouterr().err.strip()
        assert done.value.code == 2 and err.startswith("error:") and "\n" not in err
        assert not (tmp_path / "t.db").exists()
