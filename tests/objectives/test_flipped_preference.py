"""One mistaken preference must not decide the reward (issue 17, the first "must show").

A cart-pole session taught by the noisy teacher, its last preference flipped on purpose: the
final, full-length episode judged worse than the early failure before it. SOAP's paper update
turns (nearly) every weight negative and the warning line says so; the default learner of
task files and new users (SOAP with the bounded step and the green light's comparisons) keeps
a reward under which RL from the taught policy still balances.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from soaprl.objectives.early_end import early_end_warning
from soaprl.objectives.learners import RECOMMENDED_SOAP, get_learner


@pytest.fixture(scope="module")
def flipped(tmp_path_factory):
    from soaprl.teaching import TeachConfig, teach

    result = teach(TeachConfig(teacher="noisy", seed=0, max_episodes=40),
                   tmp_path_factory.mktemp("flip") / "s.db")
    session = result.session
    last = session.episodes[-1]
    assert result.solved and last.length == 5000 and session.episodes[-2].length < 2000
    assert last.preference == 1
    return replace(session, episodes=(*session.episodes[:-1], replace(last, preference=-1)))


def test_paper_update_gives_the_warning_and_the_default_learner_does_not(flipped) -> None:
    from soaprl.task import get_task

    spec = get_task("cartpole").reward_features()
    paper = get_learner("soap", {"update": "paper", "green_light": False}).learn([flipped], spec)
    assert np.mean(paper.effective_w < 0) > 0.8  # the one mistake turned the weights negative
    line = early_end_warning(paper, [flipped])
    assert line is not None and "\n" not in line and "ending an episode early" in line
    assert early_end_warning(paper) == line  # the same line from the reward file alone (inspect, train)

    robust = get_learner("soap", RECOMMENDED_SOAP).learn([flipped], spec)
    assert np.all(robust.effective_w >= 0)
    assert early_end_warning(robust, [flipped]) is None


def test_rl_from_the_taught_policy_under_the_default_learner_keeps_balancing(flipped) -> None:
    import soaprl.api as api
    from soaprl.rl.training import run_training_many
    from soaprl.task import get_task

    spec = get_task("cartpole").reward_features()
    reward = get_learner("soap", RECOMMENDED_SOAP).learn([flipped], spec)
    config = api.train_config("cartpole", reward=reward, scenario="nominal-run1", episodes=20,
                              init_policy=flipped, seed=0, eval_every=10)
    # The taught policy is rolled out first so it enters PoWER's memory (the reuse protocol;
    # without it 2 of these 10 runs lose the taught policy under every reward, the env's too).
    runs = run_training_many(replace(config, roll_out_start=True), range(10))
    balanced = sum(int(r.eval_steps[-1]) >= 0.9 * 5000 for r in runs)
    assert balanced >= 9, [int(r.eval_steps[-1]) for r in runs]


def test_learn_reward_and_inspect_print_the_warning_line(flipped, tmp_path) -> None:
    from soaprl.store.sessions import SessionWriter
    from tests.conftest import run_cli

    meta = {k: v for k, v in flipped.config.items()
            if k not in ("kind", "schema_version", "soaprl_version", "created", "meta_checksum")}
    writer = SessionWriter.create(tmp_path / "flipped.db", meta)
    for ep, w in zip(flipped.episodes, flipped.weights, strict=True):
        writer.append(ep, w, flipped.policy_theta, flipped.psi)
    writer.close()
    paper = run_cli("learn-reward", str(tmp_path / "flipped.db"), "--update", "paper",
                    "--out", str(tmp_path / "paper.json"))
    assert paper.returncode == 0, paper.stderr
    lines = [x for x in paper.stderr.splitlines() if x.startswith("warning:")]
    assert len(lines) == 1 and "ending an episode early" in lines[0]
    shown = run_cli("inspect", str(tmp_path / "paper.json"))
    assert shown.returncode == 0 and "warning: this soap reward pays more" in shown.stderr
