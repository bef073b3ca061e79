"""Cart-pole scenarios and their configs: both teaching starts, the heavy pole with either start."""

from __future__ import annotations

import numpy as np

from soaprl.experiments.config import builtin_config
from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
from soaprl.tasks.cartpole.scenarios import SCENARIOS


def test_fig2_runs_from_both_teaching_starts() -> None:
    starts = {tuple(SCENARIOS[c.scenario].env_options["init_state"])
              for name in ("cartpole-fig2", "cartpole-fig2-run1") for c in builtin_config(name).curves}
    assert starts == {tuple(s) for s in PAPER_INIT_STATES}
    for name in ("cartpole-fig2", "cartpole-fig2-run1"):
        assert {k for k in SCENARIOS[builtin_config(name).curves[0].scenario].env_options} == {"init_state"}


def test_the_heavy_pole_comes_with_and_without_a_new_start() -> None:
    new, same = SCENARIOS["heavy-pole"].env_options, SCENARIOS["heavy-pole-teach-start"].env_options
    assert new["masspole"] == same["masspole"] == 0.2
    assert tuple(same["init_state"]) == PAPER_INIT_STATES[1]
    assert not np.allclose(new["init_state"], PAPER_INIT_STATES[1])
    assert "new start" in SCENARIOS["heavy-pole"].description
    assert "dynamics only" in SCENARIOS["heavy-pole-teach-start"].description
    for name in ("cartpole-fig4a-teach-start", "cartpole-fig4a-teach-start-quick"):
        cfg = builtin_config(name)
        assert {c.scenario for c in cfg.curves} == {"heavy-pole-teach-start"}
        assert [c.reward for c in cfg.curves] == [c.reward for c in builtin_config("cartpole-fig4a").curves]


def test_every_builtin_config_evaluates_every_10_episodes() -> None:
    from soaprl.experiments.config import builtin_config_names

    assert all(builtin_config(n).rl.eval_every == 10 for n in builtin_config_names("cartpole"))


def test_the_steady_configs_choose_the_criterion_and_bad_ones_are_refused() -> None:
    import tomllib
    from pathlib import Path

    import pytest

    from soaprl.errors import SoaprlError
    from soaprl.experiments.config import PAPER_REWARDS, load_config, parse_config

    root = Path(__file__).resolve().parents[3] / "src/soaprl/tasks/cartpole/configs/steady"
    for name in ("cartpole-fig2-steady", "cartpole-fig4b-steady"):
        cfg, plain = load_config(root / f"{name}.toml"), builtin_config(name.replace("-steady", ""))
        assert cfg.teaching.teach_options() == {"criterion": "steady"}
        # The paper's curves of the plain figure (which also carries soaprl's variant curves).
        paper = tuple(c for c in plain.curves if c.reward in PAPER_REWARDS)
        assert cfg.curves == paper and cfg.rl == plain.rl and cfg.figure == plain.figure + "-steady"
    # The default teacher adds nothing to the teaching jobs (their keys stay as they were).
    assert builtin_config("cartpole-fig2").teaching.teach_options() == {}
    text = ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'\n[teaching]\ncriterion = 'pretty'\n"
            "[[curves]]\nreward = 'soap'\n")
    with pytest.raises(SoaprlError, match=r"\[teaching\] unknown preference criterion 'pretty'"):
        parse_config(tomllib.loads(text))
