"""Minari export: a session round-trips through minari.load_dataset; bad input writes nothing."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("minari")
pytest.importorskip("h5py")

import minari  # noqa: E402

import soaprl  # noqa: E402
from soaprl.errors import SoaprlError  # noqa: E402
from soaprl.export import export_minari  # noqa: E402
from tests.conftest import assert_one_line_error  # noqa: E402

PENDULUM = Path(__file__).resolve().parents[1] / "examples" / "pendulum" / "pendulum.toml"


@pytest.fixture(scope="module")
def taught(tmp_path_factory):
    """A finished three-episode cart-pole session and its SOAP reward file."""
    folder = tmp_path_factory.mktemp("taught")
    result = soaprl.teach("cartpole", seed=3, session=folder / "run.db", max_episodes=3)
    result.reward.save(folder / "run.reward.json")
    return result


def _load(root: Path, dataset_id: str, monkeypatch) -> minari.MinariDataset:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    return minari.load_dataset(dataset_id)


def test_a_session_round_trips_through_minari(taught, tmp_path, monkeypatch):
    session = taught.session
    path = export_minari(session.path, "soaprl/cartpole-taught-v0", out=tmp_path / "datasets")
    assert path == tmp_path / "datasets" / "soaprl" / "cartpole-taught-v0"
    ds = _load(tmp_path / "datasets", "soaprl/cartpole-taught-v0", monkeypatch)
    assert ds.total_episodes == len(session.episodes) == 3
    assert ds.total_steps == sum(ep.length for ep in session.episodes)
    metas = list(ds.storage.get_episode_metadata(range(3)))
    for data, ep, w, meta in zip(ds.iterate_episodes(), session.episodes, session.weights, metas,
                                 strict=True):
        assert np.array_equal(data.observations[:-1], ep.states)  # exact: a deterministic replay
        assert np.array_equal(data.actions, ep.actions)
        # The cart-pole's env reward is +1 a step: the rewards sum to the recorded return.
        assert np.all(data.rewards == 1.0) and data.rewards.sum() == ep.baseline_return
        assert data.terminations[-1] == ep.terminated and not data.terminations[:-1].any()
        assert data.truncations[-1] == (not ep.terminated)
        assert np.array_equal(data.infos["correction"][:-1], ep.corrections)
        assert not data.infos["correction"][-1].any() and data.infos["correction"].dtype == np.int8
        assert meta["preference"] == ep.preference and bool(meta["green_light"]) == ep.green_light
        assert np.array_equal(meta["soap_w"], w)
    assert metas[-1]["green_light"]
    recorded = ds.storage.metadata["soaprl"]
    assert recorded["session"] == session.content_hash and recorded["rewards"] == "env"
    assert np.array_equal(recorded["soap_w_init"], session.w_init)


def test_a_learned_reward_becomes_the_datasets_rewards(taught, tmp_path, monkeypatch):
    reward_file = Path(taught.session.path).with_suffix(".reward.json")
    export_minari(taught.session.path, "taught-soap-v1", reward=reward_file, out=tmp_path)
    ds = _load(tmp_path, "taught-soap-v1", monkeypatch)
    for data, ep in zip(ds.iterate_episodes(), taught.session.episodes, strict=True):
        assert np.allclose(data.rewards, taught.reward.batch(ep.states), rtol=0, atol=1e-12)
        assert np.all(data.infos["env_reward"][1:] == 1.0)
    assert ds.storage.metadata["soaprl"]["reward_identity"] == taught.reward.identity_hash()


def test_a_task_file_session_with_a_state_function_and_truncation(tmp_path, monkeypatch):
    result = soaprl.teach(PENDULUM, seed=0, session=tmp_path / "p.db", max_episodes=2)
    export_minari(tmp_path / "p.db", "pendulum-v0", out=tmp_path / "ds")
    ds = _load(tmp_path / "ds", "pendulum-v0", monkeypatch)
    data = ds[0]
    ep = result.session.episodes[0]
    assert data.observations.shape == (201, 2) and np.array_equal(data.observations[:-1], ep.states)
    assert data.truncations[-1] and not data.terminations.any()
    # Pendulum-v1's own (negative) reward, which the session keeps only as a sum.
    assert np.all(data.rewards <= 0) and data.rewards.sum() == pytest.approx(ep.baseline_return)


def _nothing_under(root: Path) -> bool:
    return not root.exists() or not any(root.rglob("*"))


def test_cli_export_and_its_bad_input(cli, taught, tmp_path, capsys):
    src = Path(taught.session.path)
    out = tmp_path / "datasets"
    proc = cli("export", str(src), "--format", "minari", "--dataset-id", "soaprl/cp-v0",
               "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["path"] == str(out / "soaprl" / "cp-v0")
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    # The same id again: refused, the dataset untouched.
    proc = cli("export", str(src), "--dataset-id", "soaprl/cp-v0", "--out", str(out))
    assert_one_line_error(proc)
    assert "already exists" in proc.stderr and sorted(p.relative_to(out) for p in out.rglob("*")) == before

    bad = tmp_path / "bad"
    unfinished = tmp_path / "unfinished.db"
    unfinished.write_bytes(src.read_bytes())
    with sqlite3.connect(unfinished) as conn:  # the last green light not given (schema 3)
        conn.execute("DELETE FROM answers WHERE kind = 'green_light' AND "
                     "episode = (SELECT MAX(episode) FROM answers)")
    corrupt = tmp_path / "corrupt.db"
    corrupt.write_bytes(src.read_bytes()[:100])  # an SQLite header and nothing else
    garbage = tmp_path / "garbage.db"
    garbage.write_bytes(b"not a session at all" * 10)
    pendulum = soaprl.get_task(PENDULUM).reward_features()
    alien = soaprl.LinearReward(spec=pendulum, w=np.zeros(pendulum.n_features), task="pendulum")
    alien_file = alien.save(tmp_path / "pendulum.reward.json")
    cases = [
        ((str(unfinished), "--dataset-id", "x-v0"), "unfinished"),
        ((str(corrupt), "--dataset-id", "x-v0"), str(corrupt)),
        ((str(garbage), "--dataset-id", "x-v0"), "not a soaprl session"),
        ((str(tmp_path / "missing.db"), "--dataset-id", "x-v0"), "no such session"),
        ((str(src), "--dataset-id", "x-v0", "--reward", str(alien_file)), "not 'cartpole'"),
        ((str(src), "--dataset-id", "no-version"), "NAME-vN"),
        ((str(src), "--dataset-id", "x-v0", "--format", "d4rl"), "unknown --format"),
    ]
    for args, message in cases:
        code, err = _main_in_process("export", *args, "--out", str(bad), capsys=capsys)
        assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error:"), (args, err)
        assert message in err, (args, err)
        assert _nothing_under(bad), args


def _main_in_process(*argv: str, capsys) -> tuple[int, str]:
    # The CLI's own entry point without a subprocess: the suite pays for imports once.
    from soaprl.cli.main import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:
        main(list(argv))
    return int(stop.value.code), capsys.readouterr().err.strip()


def test_an_env_that_does_not_replay_is_refused(taught, tmp_path):
    # Shift one recorded action: the replay leaves the recorded states and the export stops.
    from dataclasses import replace

    session = taught.session
    ep = session.episodes[1]
    actions = ep.actions.copy()
    actions[3] += 0.5
    edited = replace(session, episodes=(session.episodes[0], replace(ep, actions=actions),
                                        *session.episodes[2:]))
    with pytest.raises(SoaprlError, match="does not reproduce its state 4"):
        export_minari(edited, "edited-v0", out=tmp_path / "ds")
    assert _nothing_under(tmp_path / "ds")


def test_without_minari_the_export_says_what_to_install(cli, taught, tmp_path):
    blocked = tmp_path / "blocked" / "minari"
    blocked.mkdir(parents=True)
    (blocked / "__init__.py").write_text("raise ImportError('not installed')\n")
    proc = cli("export", taught.session.path, "--dataset-id", "x-v0", "--out", str(tmp_path / "ds"),
               env={"PYTHONPATH": str(blocked.parent)})
    assert_one_line_error(proc)
    assert proc.returncode == 2 and "install soaprl[minari]" in proc.stderr
