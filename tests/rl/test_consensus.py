"""PoWER's ``consensus``: a rollout enters the memory only where enough of the reward's
ensemble members rank it no worse than the first; the generic rollout scores the members;
configs, task files and the command line refuse it where it cannot be judged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward
from soaprl.rl.gym_rollout import GymRollout
from soaprl.rl.search import Power, PowerConfig
from soaprl.rl.training import TrainConfig
from soaprl.task import get_task
from tests.test_taskfile import BASE, _write

PENDULUM = Path(__file__).resolve().parents[2] / "examples" / "pendulum" / "pendulum.toml"


def _with_members(task, members: int = 5, seed: int = 0) -> LinearReward:  # noqa: ANN001
    spec = task.reward_features()
    rng = np.random.default_rng(seed)
    w = rng.normal(size=spec.n_features)
    return LinearReward(spec, w, task.name, scale=0.5, task_hash=task.source_hash,
                        ensemble=w + 0.3 * rng.normal(size=(members, spec.n_features)))


@pytest.mark.parametrize("share, admitted", [(1.0, False), (0.75, True), (0.0, True)])
def test_a_rollout_enters_only_where_enough_members_agree(share, admitted):
    p = Power(np.zeros(2), PowerConfig(sigma=1.0, n_best=4, consensus=share))
    p.tell(np.zeros(2), 0.0, members=np.array([0.0, 0.0, 0.0, 0.0]))
    # Better under the reward and under three members of four; one member ranks it lower.
    p.tell(np.ones(2), 1.0, members=np.array([1.0, 1.0, 0.5, -0.1]))
    assert (p.mean[0] > 0) == admitted
    # Without members (the env's own reward) consensus has nothing to judge: it is admitted.
    q = Power(np.zeros(2), PowerConfig(sigma=1.0, n_best=4, consensus=share))
    q.tell(np.zeros(2), 0.0)
    q.tell(np.ones(2), 1.0)
    assert q.mean[0] > 0


def test_the_rollout_scores_every_member_as_its_own_reward_would():
    task = get_task(PENDULUM)
    reward = _with_members(task)
    theta = np.random.default_rng(1).normal(size=task.policy_features().n_features)
    out = GymRollout(task, reward=reward).run(theta, record=True)
    assert out.member_returns.shape == (5,)
    for k, row in enumerate(reward.ensemble):
        member = LinearReward(reward.spec, row, task.name, scale=reward.scale)
        assert out.member_returns[k] == pytest.approx(member.episode_return(out.states), rel=1e-12)
    plain = LinearReward(reward.spec, reward.w, task.name, scale=0.5, task_hash=task.source_hash)
    alone = GymRollout(task, reward=plain).run(theta)
    assert alone.member_returns is None and alone.ret == out.ret  # the reward's own return: bit for bit


def test_configs_refuse_consensus_where_it_cannot_be_judged(tmp_path):
    path = str(_write(tmp_path, BASE + "[search]\nconsensus = 1.0\n"))
    task = get_task(path)
    assert task.search_defaults["power"]["consensus"] == 1.0
    spec = task.reward_features()
    lone = LinearReward(spec, np.ones(spec.n_features), task.name, task_hash=task.source_hash)
    with pytest.raises(SoaprlError, match="needs a reward with an ensemble") as err:
        TrainConfig(task=path, reward=lone.to_dict())
    assert "\n" not in str(err.value)
    TrainConfig(task=path)  # the env's reward: nothing to agree on
    TrainConfig(task=path, reward=lone.to_dict(), search={"consensus": 0.0})
    TrainConfig(task=path, reward=_with_members(task).to_dict())
    cart = get_task("cartpole")
    members = LinearReward(cart.reward_features(), np.zeros(cart.reward_features().n_features),
                           "cartpole", ensemble=np.zeros((2, cart.reward_features().n_features)))
    with pytest.raises(SoaprlError, match="compiled rollout scores no reward ensemble"):
        TrainConfig(task="cartpole", reward=members.to_dict(), search={"consensus": 1.0})
    for bad in ("1.5", "-0.1", "true", '"all"'):
        with pytest.raises(SoaprlError, match="search.consensus: expected a share"):
            get_task(str(_write(tmp_path, BASE + f"[search]\nconsensus = {bad}\n", "bad.toml")))
    with pytest.raises(SoaprlError, match="consensus must be a share"):
        PowerConfig(consensus=2.0)


def test_the_command_line_sets_and_checks_it(tmp_path):
    from soaprl.cli.train import build_config

    path = str(_write(tmp_path, BASE, "t.toml"))
    config = build_config(path, "baseline", None, None, 5, 0, "power", 5, consensus=0.5)
    assert config.run_search_options["consensus"] == 0.5
    assert "consensus" in config.to_dict()["search"]
    assert "consensus" not in build_config(path, "baseline", None, None, 5, 0, "power", 5,
                                           consensus=0.0).to_dict()["search"]  # old hashes hold
    for kw, words in (({"consensus": 1.5}, "share from 0 to 1"),
                      ({"consensus": float("nan")}, "share from 0 to 1")):
        with pytest.raises(SoaprlError, match=words):
            build_config(path, "baseline", None, None, 5, 0, "power", 5, **kw)
    with pytest.raises(SoaprlError, match="--consensus is a rule of PoWER"):
        build_config(path, "baseline", None, None, 5, 0, "cem", 5, consensus=1.0)
