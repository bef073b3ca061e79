"""PoWER's ``floor_at_start``: a rollout worse than the first (a reuse run's taught policy)
never enters the memory; off, nothing changes; task files, the CLI and the compiled mirror."""

from __future__ import annotations

import json

import numpy as np
import pytest

from soaprl.cli.main import main as cli_main
from soaprl.errors import SoaprlError
from soaprl.rl.search import Power, PowerConfig, RestartConfig, make_search, return_weights
from soaprl.rl.training import TrainConfig
from soaprl.task import get_task
from tests.rl.test_compiled_search import _drive
from tests.test_taskfile import BASE, _write


def test_the_memory_holds_only_rollouts_at_least_as_good_as_the_first():
    p = Power(np.zeros(2), PowerConfig(sigma=1.0, n_best=4, floor_at_start=True))
    told = [([0.0, 0.0], 2.0), ([1.0, 0.0], 1.0), ([0.0, 1.0], 3.0), ([5.0, 5.0], -4.0),
            ([2.0, 2.0], 2.0)]
    for theta, ret in told:
        p.tell(np.array(theta), ret)
    assert p.floor == 2.0
    # kept: the start (2.0), [0, 1] (3.0) and the tie [2, 2] (2.0); the two worse ones never
    kept = np.array([[0.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    u = return_weights(np.array([2.0, 3.0, 2.0]), "exp", 3.0)
    np.testing.assert_allclose(p.mean, u @ kept / u.sum())
    plain = Power(np.zeros(2), PowerConfig(sigma=1.0, n_best=4))
    for theta, ret in told:
        plain.tell(np.array(theta), ret)
    assert plain.floor == -np.inf and not np.allclose(plain.mean, p.mean)


def test_worse_explorations_leave_the_start_where_it_is():
    # Nothing beats the start: with the floor the mean stays the start; without it, it drifts.
    rng = np.random.default_rng(0)
    theta0 = rng.normal(size=4)
    means = {}
    for floor in (False, True):
        search = make_search("power", theta0, {"sigma": 0.5, "sigma_min": 0.05,
                                               "floor_at_start": floor}, RestartConfig(0))
        search.tell(theta0.copy(), 0.0)
        for _ in range(30):
            theta = search.ask(rng)
            search.tell(theta, -float(np.sum((theta - theta0) ** 2)))
        means[floor] = search.mean.copy()
    np.testing.assert_array_equal(means[True], theta0)
    assert np.linalg.norm(means[False] - theta0) > 0.05


@pytest.mark.parametrize("cap_ties", [False, True])
def test_the_compiled_mirror_follows_the_floor(cap_ties):
    rng = np.random.default_rng(4)
    returns = np.concatenate([[5.0], rng.normal(5.0, 2.0, 80), [1.0] * 5, 10.0 + rng.random(40)])
    failed = np.concatenate([[False], rng.random(85) < 0.5, np.zeros(40, bool)])
    means = _drive("power", {"n_best": 4, "cap_ties": cap_ties, "floor_at_start": True}, returns,
                   failed, RestartConfig(patience=25, tol=0.5))
    for a, b, sa, sb in means:
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-12)
    plain = _drive("power", {"n_best": 4, "cap_ties": cap_ties}, returns, failed,
                   RestartConfig(patience=25, tol=0.5))
    assert not np.allclose(means[40][0], plain[40][0])


def test_task_file_and_command_line(tmp_path, capsys, monkeypatch):
    on = get_task(str(_write(tmp_path, BASE + "[search]\nfloor_at_start = true\n", "on.toml")))
    assert on.search_defaults["power"]["floor_at_start"] is True
    assert "floor_at_start" not in on.search_defaults["cem"]
    with pytest.raises(SoaprlError, match="search.floor_at_start"):
        get_task(str(_write(tmp_path, BASE + "[search]\nfloor_at_start = 1\n", "bad.toml")))
    # Off against a task file that turns it on survives the config's round trip (jobs, workers).
    on_path = str(tmp_path / "on.toml")
    off_there = TrainConfig(task=on_path, search={"floor_at_start": False})
    assert TrainConfig.from_dict(off_there.to_dict()).run_search_options["floor_at_start"] is False
    assert TrainConfig.from_dict(TrainConfig(task=on_path).to_dict()).run_search_options[
        "floor_at_start"] is True
    path = str(_write(tmp_path, BASE))
    off = TrainConfig(task=path)
    assert "floor_at_start" not in off.to_dict()["search"]  # hashes from before the option hold
    assert TrainConfig(task=path, search={"floor_at_start": True}).to_dict()["search"]["floor_at_start"]
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as done:
        cli_main(["train", path, "--method", "cem", "--floor-at-start", "--runs", "1",
                  "--episodes", "2"])
    err = capsys.readouterr().err.strip()
    assert done.value.code == 2 and "--floor-at-start" in err and "\n" not in err
    with pytest.raises(SystemExit) as done:
        cli_main(["train", path, "--floor-at-start", "--runs", "1", "--episodes", "3",
                  "--eval-every", "1", "--workers", "1", "--json"])
    assert done.value.code in (0, None)
    assert json.loads(capsys.readouterr().out)["runs"] == 1
