"""Exploration scaled to the task: ``sigma = "auto"`` from the policy's own features, relative
to the taught weights for reuse; the built-in tasks keep their tuned numbers (and hashes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from soaprl.cli.main import main as cli_main
from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.rl.training import AUTO_ACTION_SIGMA, REUSE_EXPLORATION, TrainConfig, auto_sigma
from soaprl.task import get_task
from tests.test_taskfile import BASE, _write


@pytest.mark.parametrize("additive", [False, True])
def test_auto_sigma_moves_the_action_by_the_target_at_concentrated_states(additive):
    sigmas = []
    for d in (2, 4, 6):
        spec = RBFSpec.grid(range(d), [-1.0] * d, [1.0] * d, [3] * d, d, additive=additive)
        sigma = auto_sigma(spec)
        x = np.random.default_rng(5).uniform(-1, 1, size=(2000, d))
        norms = np.linalg.norm(spec.batch(x), axis=1)
        # sigma |f(s)| is the action's exploration std: about the target at the 95th percentile.
        assert sigma * np.quantile(norms, 0.95) == pytest.approx(AUTO_ACTION_SIGMA, rel=0.1)
        sigmas.append(sigma)
    if not additive:  # the grid's f concentrates less as it grows: sigma grows with it
        assert sigmas[0] < sigmas[1] < sigmas[2]


def test_task_files_default_to_auto_and_reuse_stays_relative_to_the_taught_weights(tmp_path):
    path = str(_write(tmp_path, BASE))
    n = get_task(path).policy_features().n_features
    scratch = TrainConfig(task=path)
    assert scratch.search_options["sigma"] == "auto"
    run = scratch.run_search_options
    expected = auto_sigma(get_task(path).policy_features())
    assert run["sigma"] == pytest.approx(expected) and run["sigma_min"] == pytest.approx(0.1 * expected)
    assert scratch.to_dict()["sigma_resolved"]["sigma"] == pytest.approx(expected)
    small = tuple([0.05] * n)  # taught weights far smaller than the auto sigma
    reuse = TrainConfig(task=path, init_theta=small).run_search_options
    assert reuse["sigma"] == pytest.approx(REUSE_EXPLORATION * 0.05)
    assert TrainConfig.from_dict(scratch.to_dict()).config_hash() == scratch.config_hash()
    fixed = get_task(str(_write(tmp_path, BASE + "[search]\nsigma = 2.0\n", "fixed.toml")))
    assert fixed.search_defaults["power"] == {"sigma": 2.0}
    with pytest.raises(SoaprlError, match="search.sigma"):
        get_task(str(_write(tmp_path, BASE + "[search]\nsigma = -1\n", "bad.toml")))


def test_the_builtin_tasks_keep_their_tuned_sigma_and_hashes():
    config = TrainConfig()
    assert config.run_search_options["sigma"] == 3.0 and "sigma_resolved" not in config.to_dict()
    assert config.resolved_sigma() == {}


def test_train_sigma_on_the_command_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = str(_write(tmp_path, BASE))
    with pytest.raises(SystemExit) as done:
        cli_main(["train", path, "--runs", "1", "--episodes", "2", "--eval-every", "1",
                  "--sigma", "0.7", "--workers", "1", "--json"])
    assert done.value.code in (0, None)
    assert json.loads(capsys.readouterr().out)["sigma"] == 0.7
    with pytest.raises(SystemExit) as done:
        cli_main(["train", path, "--sigma", "wide", "--runs", "1", "--episodes", "2"])
    err = capsys.readouterr().err.strip()
    assert done.value.code == 2 and err.startswith("error:") and "--sigma" in err and "\n" not in err
