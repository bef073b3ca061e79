"""run_training is pure; 1 and 2 workers give the same curves; policy reuse; results store."""

from __future__ import annotations

import multiprocessing
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.results import ResultsStore
from soaprl.rl.training import TrainConfig, run_training, train
from tests.rl.helpers import lqr_theta

SMALL = TrainConfig(episodes=60, eval_every=20, max_steps=2000, seed=5)


def _same(a, b) -> bool:  # noqa: ANN001
    return (
        np.array_equal(a.steps, b.steps)
        and np.array_equal(a.returns, b.returns)
        and np.array_equal(a.eval_steps, b.eval_steps)
        and np.array_equal(a.final_theta, b.final_theta)
    )


def test_run_training_is_a_pure_function_of_config_and_index() -> None:
    a, b, c = run_training(SMALL, 3), run_training(SMALL, 3), run_training(SMALL, 4)
    assert _same(a, b) and not _same(a, c)
    assert a.steps.shape == (60,) and list(a.eval_episodes) == [0, 20, 40, 60]
    assert a.key == SMALL.run_key(3) != c.key


def test_run_keys_ignore_nothing_that_shapes_the_numbers() -> None:
    keys = {
        SMALL.run_key(0),
        TrainConfig(episodes=60, eval_every=20, max_steps=2000, seed=6).run_key(0),
        TrainConfig(episodes=60, eval_every=20, max_steps=2000, seed=5,
                    scenario="heavy-cart").run_key(0),
        TrainConfig(episodes=60, eval_every=20, max_steps=2000, seed=5,
                    search={"sigma": 1.0}).run_key(0),
    }
    assert len(keys) == 4
    assert TrainConfig.from_dict(SMALL.to_dict()).config_hash() == SMALL.config_hash()


def test_one_and_two_workers_give_identical_curves() -> None:
    one = sorted(train(SMALL, range(4), workers=1), key=lambda r: r.run_index)
    two = sorted(train(SMALL, range(4), workers=2), key=lambda r: r.run_index)
    assert [r.run_index for r in two] == [0, 1, 2, 3]
    assert all(_same(a, b) for a, b in zip(one, two, strict=True))


def test_policy_reuse_starts_from_the_taught_policy() -> None:
    theta = tuple(float(v) for v in lqr_theta())
    reuse = TrainConfig(episodes=20, eval_every=10, init_theta=theta)
    r = run_training(reuse, 0)
    assert r.eval_steps[0] == 5000  # the reused policy balances the nominal start already
    scratch = run_training(TrainConfig(episodes=20, eval_every=10), 0)
    assert scratch.eval_steps[0] < 100
    with pytest.raises(SoaprlError):
        run_training(TrainConfig(episodes=5, init_theta=(0.0, 1.0)), 0)


def test_bad_configs_are_one_line_errors() -> None:
    for kwargs in ({"scenario": "moon"}, {"episodes": 0}, {"method": "sgd"}, {"seed": -1},
                   {"task": "visual-servo"}):
        with pytest.raises(SoaprlError):
            TrainConfig(**kwargs)


def test_results_round_trip_and_skip_stored_runs(tmp_path: Path) -> None:
    path = tmp_path / "res.db"
    results = [run_training(SMALL, i) for i in range(2)]
    with ResultsStore(path) as store:
        assert [store.write_run(SMALL, r) for r in results] == [True, True]
        assert store.write_run(SMALL, results[0]) is False
        assert store.done_keys(SMALL) == {r.key for r in results}
        back = store.read_runs(SMALL)
        assert all(_same(b.result, r) for b, r in zip(back, results, strict=True))
        assert back[0].config.config_hash() == SMALL.config_hash() and back[0].seed == 5
        curves = store.curves(SMALL)
        assert curves["steps"].shape == (2, 60)
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    conn.commit()
    conn.close()
    with pytest.raises(SoaprlError, match="newer"):
        ResultsStore(path)
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE meta SET value = 'one' WHERE key = 'schema_version'")
    with pytest.raises(SoaprlError, match="no valid results schema version"):
        ResultsStore(path)


def _write_runs(path: str, indices: list[int]) -> None:
    with ResultsStore(path) as store:
        for i in indices:
            store.write_run(SMALL, run_training(SMALL, i))


def test_concurrent_writers_do_not_corrupt_the_file(tmp_path: Path) -> None:
    path = str(tmp_path / "shared.db")
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=_write_runs, args=(path, idx)) for idx in ([0, 1, 2], [2, 3, 4])]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    with ResultsStore(path) as store:
        runs = store.read_runs(SMALL)
    assert sorted(r.result.run_index for r in runs) == [0, 1, 2, 3, 4]
    assert all(len(r.result.steps) == 60 for r in runs)


def test_store_refuses_foreign_and_unwritable_files(tmp_path: Path) -> None:
    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE steps (x)")
    conn.commit()
    conn.close()
    with pytest.raises(SoaprlError, match="not a soaprl results file"):
        ResultsStore(other)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SoaprlError, match="cannot write results"):
        ResultsStore(blocker / "res.db")
