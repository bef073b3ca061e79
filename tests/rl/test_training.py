"""run_training is pure; 1 and 2 workers give the same curves; policy reuse; results store."""

from __future__ import annotations

import multiprocessing
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.experiments.jobs import train_runs
from soaprl.rl.training import TrainConfig, run_training, run_training_many
from soaprl.store.results import ResultsStore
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


@pytest.mark.processes(2)
def test_one_and_two_workers_give_identical_curves() -> None:
    one = train_runs(SMALL, 4, workers=1)[0]
    two = train_runs(SMALL, 4, workers=2)[0]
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
                   {"task": "moon"}, {"eval_every": 2.5}):
        with pytest.raises(SoaprlError):
            TrainConfig(**kwargs)


def test_results_round_trip_and_skip_stored_runs(tmp_path: Path) -> None:
    path = tmp_path / "res.db"
    results, stats = train_runs(SMALL, 2, out=path)
    assert stats["ran"] == 2 and all(_same(a, b) for a, b in zip(results, run_training_many(SMALL, [0, 1]),
                                                                 strict=True))
    again, stats = train_runs(SMALL, 3, out=path)
    assert stats["ran"] == 1 and stats["skipped"] == 2
    assert all(_same(a, b) for a, b in zip(results, again, strict=False))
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


def test_a_flipped_result_byte_is_reported_not_read(tmp_path: Path) -> None:
    path = tmp_path / "res.db"
    train_runs(SMALL, 1, out=path)
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE jobs SET result = replace(result, '\"restarts\":0', '\"restarts\":7')")
    with ResultsStore(path) as store, pytest.raises(SoaprlError, match="corrupt"):
        store.get(next(iter(store.done_keys())))


def test_results_of_another_engine_version_are_refused_or_recomputed(tmp_path: Path) -> None:
    path = tmp_path / "res.db"
    train_runs(SMALL, 1, out=path)
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE jobs SET engine_version = engine_version - 1")
    with pytest.raises(SoaprlError, match="another engine version"):
        train_runs(SMALL, 1, out=path)
    _, stats = train_runs(SMALL, 1, out=path, recompute=True)
    assert stats["ran"] == 1
    with ResultsStore(path) as store:
        assert not store.other_engine_keys(store.done_keys())


def _write_runs(path: str, indices: list[int]) -> int:
    return train_runs(SMALL, indices, out=path)[1]["ran"]


@pytest.mark.processes(2)
def test_concurrent_writers_claim_runs_and_never_compute_one_twice(tmp_path: Path) -> None:
    path = str(tmp_path / "shared.db")
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        ran = pool.starmap(_write_runs, [(path, [0, 1, 2, 3]), (path, [0, 1, 2, 3])])
    assert sum(ran) == 4  # each run computed by exactly one of the two
    with ResultsStore(path) as store:
        rows = store.rows("train")
    assert sorted(r["payload"]["run"] for r in rows) == [0, 1, 2, 3]
    assert all(len(r["result"]["steps"]) == 60 for r in rows)


def test_store_refuses_foreign_and_unwritable_files_without_touching_them(tmp_path: Path) -> None:
    other = tmp_path / "other.db"
    conn = sqlite3.connect(other)
    conn.execute("CREATE TABLE meta (key TEXT, value TEXT)")
    conn.execute("INSERT INTO meta VALUES ('kind', 'someone-else')")
    conn.commit()
    conn.close()
    before = other.read_bytes()
    with pytest.raises(SoaprlError, match="not a soaprl results file"):
        ResultsStore(other)
    assert other.read_bytes() == before
    text = tmp_path / "notes.db"
    text.write_text("hello")
    with pytest.raises(SoaprlError, match="not a soaprl results file"):
        ResultsStore(text)
    assert text.read_text() == "hello"
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SoaprlError, match="cannot use results file"):
        ResultsStore(blocker / "res.db")
