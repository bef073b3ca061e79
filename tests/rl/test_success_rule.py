"""PoWER's ``success_rule`` (Rechenberg's 1/5 rule on sigma): sigma shrinks while explorations
stay out of the memory and grows back, never above its start, as they get in; the compiled
mirror follows it; task files and the CLI set it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.rl.search import (
    SUCCESS_DOWN,
    SUCCESS_UP,
    Power,
    PowerConfig,
    RestartConfig,
    make_search,
)
from soaprl.rl.training import TrainConfig
from soaprl.task import get_task
from tests.rl.test_compiled_search import _drive
from tests.test_taskfile import BASE, _write


def test_one_in_five_getting_in_holds_sigma_still():
    assert SUCCESS_UP / 5 == pytest.approx(4 * SUCCESS_DOWN / 5)


def test_sigma_shrinks_on_failures_and_grows_back_capped_at_its_start():
    p = Power(np.zeros(3), PowerConfig(sigma=1.0, sigma_min=0.01, sigma_decay=1.0, n_best=3,
                                       floor_at_start=True, success_rule=True))
    p.tell(np.zeros(3), 0.0)  # the start: it sets the floor and leaves sigma alone
    assert np.all(p.sigma == 1.0)
    for k in range(1, 13):  # twelve worse explorations: none gets in
        p.tell(np.ones(3), -1.0 - k)
    np.testing.assert_allclose(p.sigma, math.exp(-12 * SUCCESS_DOWN))
    np.testing.assert_array_equal(p.mean, np.zeros(3))
    p.tell(np.full(3, 0.1), 1.0)  # one better: in
    np.testing.assert_allclose(p.sigma, math.exp(-12 * SUCCESS_DOWN + SUCCESS_UP))
    for _ in range(10):
        p.tell(np.full(3, 0.1), 2.0)
    np.testing.assert_array_equal(p.sigma, 1.0)  # never above the start
    floor = Power(np.zeros(1), PowerConfig(sigma=1.0, sigma_min=0.5, sigma_decay=1.0,
                                           floor_at_start=True, success_rule=True))
    for k in range(40):
        floor.tell(np.ones(1), -float(k))
    assert floor.sigma[0] == 0.5


def test_off_nothing_changes():
    rng = np.random.default_rng(3)
    told = [(rng.normal(size=4), float(r)) for r in rng.normal(size=30)]
    a = Power(np.zeros(4), PowerConfig(sigma=1.0))
    b = Power(np.zeros(4), PowerConfig(sigma=1.0, success_rule=False))
    for theta, ret in told:
        a.tell(theta, ret)
        b.tell(theta, ret)
    np.testing.assert_array_equal(a.sigma, b.sigma)
    np.testing.assert_array_equal(a.mean, b.mean)


def test_from_a_start_nothing_beats_exploration_closes_in():
    rng = np.random.default_rng(0)
    theta0 = rng.normal(size=4)
    sigmas = {}
    for rule in (False, True):
        search = make_search("power", theta0, {"sigma": 0.5, "sigma_min": 0.005,
                                               "floor_at_start": True, "success_rule": rule},
                             RestartConfig(0))
        search.tell(theta0.copy(), 0.0)
        for _ in range(60):
            theta = search.ask(rng)
            search.tell(theta, -float(np.sum((theta - theta0) ** 2)))
        sigmas[rule] = float(search.search.sigma.mean())
    assert sigmas[True] < 0.05 < sigmas[False]


@pytest.mark.parametrize("floor", [False, True])
def test_the_compiled_mirror_follows_the_success_rule(floor):
    rng = np.random.default_rng(5)
    returns = np.concatenate([[5.0], rng.normal(4.0, 2.0, 80), 10.0 + rng.random(40)])
    failed = rng.random(121) < 0.3
    options = {"n_best": 4, "sigma_decay": 0.99, "floor_at_start": floor, "success_rule": True}
    means = _drive("power", options, returns, failed, RestartConfig(patience=25, tol=0.5))
    for a, b, sa, sb in means:
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(sb, sa, rtol=1e-12, atol=1e-12)
    plain = _drive("power", {**options, "success_rule": False}, returns, failed,
                   RestartConfig(patience=25, tol=0.5))
    assert not np.allclose([m[2] for m in means], [m[2] for m in plain])


def test_task_files_and_configs_carry_it(tmp_path):
    on_path = str(_write(tmp_path, BASE + "[search]\nsuccess_rule = true\n", "on.toml"))
    on = get_task(on_path)
    assert on.search_defaults["power"]["success_rule"] is True
    assert "success_rule" not in on.search_defaults["cem"]
    with pytest.raises(SoaprlError, match="search.success_rule"):
        get_task(str(_write(tmp_path, BASE + "[search]\nsuccess_rule = \"yes\"\n", "bad.toml")))
    assert TrainConfig(task=on_path).run_search_options["success_rule"] is True
    off_there = TrainConfig(task=on_path, search={"success_rule": False})
    assert TrainConfig.from_dict(off_there.to_dict()).run_search_options["success_rule"] is False
    path = str(_write(tmp_path, BASE, "plain.toml"))
    assert "success_rule" not in TrainConfig(task=path).to_dict()["search"]  # old hashes hold


def test_the_cli_sets_it_and_refuses_it_where_it_is_no_rule(tmp_path):
    from soaprl.cli.train import build_config

    path = str(_write(tmp_path, BASE, "t.toml"))
    config = build_config(path, "baseline", None, None, 5, 0, "power", 5, success_rule=True)
    assert config.run_search_options["success_rule"] is True
    with pytest.raises(SoaprlError, match="--success-rule is a rule of PoWER"):
        build_config(path, "baseline", None, None, 5, 0, "cem", 5, success_rule=True)
