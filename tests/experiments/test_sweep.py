"""The sweep runner: identical numbers on every executor, resumable after SIGKILL, shared files."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.executors import LocalExecutor, make_executor
from soaprl.experiments.config import (
    PAPER_REWARDS,
    VARIANT_REWARDS,
    builtin_config,
    load_config,
    parse_config,
)
from soaprl.experiments.sweep import run_sweep
from soaprl.store.results import STALE_CLAIM_S
from tests.conftest import assert_one_line_error, run_cli

SMALL = """
name = "small"
task = "cartpole"
figure = "2"
title = "small sweep"
[teaching]
seeds = [0, 1]
init_states = [[0.0, 0.0, 0.0, 0.01], [0.0, 0.0, 0.0, -0.6]]
[rl]
runs = 4
episodes = 40
eval_every = 20
[[curves]]
reward = "soap"
[[curves]]
reward = "baseline"
[[curves]]
reward = "reirlp"
scenario = "heavy-cart"
reuse = true
[[claims]]
text = "SOAP beats the baseline"
check = "greater"
args = { a = "soap", b = "baseline" }
"""


def _small(tmp_path: Path, episodes: int = 40) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(SMALL.replace("episodes = 40", f"episodes = {episodes}"))
    return path


def _numbers(results) -> list[np.ndarray]:
    return [a for r in results for c in r.curves for a in (c.steps, c.returns, c.eval_steps)]


@pytest.mark.processes(4)
def test_same_numbers_on_one_and_two_workers_and_ray(tmp_path):
    cfg = load_config(_small(tmp_path))
    one = _numbers(run_sweep([cfg], tmp_path / "w1", LocalExecutor(1)))
    two = _numbers(run_sweep([cfg], tmp_path / "w2", LocalExecutor(2)))
    ray = make_executor("ray", workers=2)
    try:
        via_ray = _numbers(run_sweep([cfg], tmp_path / "ray", ray))
    finally:
        ray.close()
    for a, b, c in zip(one, two, via_ray, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    assert one[0].shape == (4, 40)
    # The runs really differ from each other (seeds are spread), and reuse starts from a policy.
    assert not np.array_equal(one[0][0], one[0][1])


def _sweep_cmd(config: Path, out: Path) -> list[str]:
    return [sys.executable, "-m", "soaprl", "reproduce", "cartpole", "--config", str(config),
            "--out", str(out), "--workers", "2"]


def test_sigkill_and_restart_equals_uninterrupted(tmp_path):
    config = _small(tmp_path, episodes=300)
    whole = tmp_path / "whole"
    assert subprocess.run(_sweep_cmd(config, whole), capture_output=True).returncode == 0
    killed = tmp_path / "killed"
    # Batches of 2 runs (the whole sweep ran its 12 in one): a kill loses only those in flight,
    # and the numbers must not depend on how runs were batched.
    env = {**os.environ, "SOAPRL_BATCH_SIZE": "2"}
    proc = subprocess.Popen(_sweep_cmd(config, killed), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True, env=env)
    db = killed / "results.db"
    deadline = time.time() + 120
    n = 0
    while time.time() < deadline:
        if db.exists():
            try:
                with sqlite3.connect(db, timeout=5) as conn:
                    n = conn.execute("SELECT COUNT(*) FROM jobs WHERE kind = 'train'").fetchone()[0]
            except sqlite3.Error:
                n = 0
            if n >= 2:
                break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 2 <= n < 12, "the sweep should be killed part-way through its 12 runs"
    started = time.time()
    again = subprocess.run(_sweep_cmd(config, killed), capture_output=True, text=True, env=env)
    assert again.returncode == 0, again.stderr
    # The killed sweep's claims are its dead process's: taken over at once, not after the
    # heartbeat timeout.
    assert time.time() - started < STALE_CLAIM_S / 2
    assert "done before" in again.stderr
    a = json.loads((whole / "summary.json").read_text())["figures"]
    b = json.loads((killed / "summary.json").read_text())["figures"]
    assert a == b


def test_two_sweeps_on_one_results_file(tmp_path):
    config = _small(tmp_path, episodes=200)
    out = tmp_path / "shared"
    cmd = _sweep_cmd(config, out)
    procs = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for _ in range(2)]
    for p in procs:
        assert p.wait(timeout=300) == 0, p.stderr.read()
    with sqlite3.connect(out / "results.db") as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        rows = conn.execute("SELECT kind, COUNT(*) FROM jobs GROUP BY kind").fetchall()
    assert dict(rows) == {"teach": 2, "train": 12}
    solo = tmp_path / "solo"
    assert subprocess.run(_sweep_cmd(config, solo), capture_output=True).returncode == 0
    assert json.loads((out / "summary.json").read_text())["figures"] == json.loads(
        (solo / "summary.json").read_text())["figures"]


def test_builtin_configs_parse():
    for fig in ("2", "3a", "3b", "4a", "4b"):
        full, quick = builtin_config(f"cartpole-fig{fig}"), builtin_config(f"cartpole-fig{fig}-quick")
        assert full.rl.runs == 50 and full.rl.episodes == 1000 and len(full.teaching.seeds) == 5
        # The paper's curves alike; the quick variant keeps only a few of soaprl's variants.
        paper = [(c.reward, c.reuse) for c in full.curves if c.reward in PAPER_REWARDS]
        assert paper == [(c.reward, c.reuse) for c in quick.curves if c.reward in PAPER_REWARDS]
        assert {(c.reward, c.reuse) for c in quick.curves} <= {(c.reward, c.reuse) for c in full.curves}
        assert full.claims
        # Claims are the paper's: none names a variant curve.
        named = [n for claim in full.claims for key in ("a", "b")
                 for n in (lambda v: v if isinstance(v, list) else [v])(claim.args.get(key))]
        assert not {str(n).removesuffix("-reuse") for n in named} & set(VARIANT_REWARDS)
    for fig in ("2", "3a", "4b"):  # the main figures carry every variant
        rewards = {c.reward for c in builtin_config(f"cartpole-fig{fig}").curves}
        assert set(VARIANT_REWARDS) <= rewards


@pytest.mark.parametrize(
    "text, match",
    [
        ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'\n[[curves]]\nreward = 'soap'\n"
         "colour = 'red'", "unknown key 'colour'"),
        ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'\n[[curves]]\nreward = 'gail'",
         "unknown reward"),
        ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'\n[[curves]]\nreward = 'soap'\n"
         "scenario = 'moon'", "unknown scenario"),
        ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'\n[rl]\nrunz = 3\n[[curves]]\n"
         "reward = 'soap'", "unknown key 'runz'"),
        ("name = 'x'\ntask = 'cartpole'\nfigure = '2'\ntitle = 't'", "missing key 'curves'"),
    ],
)
def test_bad_configs(text, match):
    import tomllib

    with pytest.raises(SoaprlError, match=match):
        parse_config(tomllib.loads(text))


def test_cli_bad_input_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x\n[[curves]")
    out = tmp_path / "out"
    for args in (["--config", str(bad)], ["--figure", "9"], ["--backend", "slurm"],
                 ["--backend", "ray", "--address", "127.0.0.1:9"], ["--workers", "0"]):
        proc = run_cli("reproduce", "cartpole", "--quick", "--out", str(out), *args, timeout=120)
        assert_one_line_error(proc)
        assert not out.exists()
    assert_one_line_error(run_cli("reproduce", "mars", "--out", str(out)))


def test_the_teacher_criterion_reaches_the_teaching_jobs(tmp_path):
    from dataclasses import replace as dc_replace

    from soaprl.experiments.sweep import teaching_jobs

    cfg = load_config(_small(tmp_path))
    default = teaching_jobs(cfg, tmp_path)
    steady = teaching_jobs(dc_replace(cfg, teaching=dc_replace(cfg.teaching, criterion="steady")), tmp_path)
    assert all(j["payload"]["teach_options"] == {} for j in default.values())
    assert all(j["payload"]["teach_options"] == {"criterion": "steady"} for j in steady.values())
    assert {j["key"] for j in default.values()}.isdisjoint(j["key"] for j in steady.values())


VARIANTS = """
name = "variants"
task = "cartpole"
figure = "2"
title = "the variants beside the paper's curves"
[teaching]
seeds = [0]
init_states = [[0.0, 0.0, 0.0, 0.01], [0.0, 0.0, 0.0, -0.6]]
max_episodes = [12, 12]
[rl]
runs = 2
episodes = 12
eval_every = 6
[[curves]]
reward = "soap"
[[curves]]
reward = "reirl"
[[curves]]
reward = "bt"
[[curves]]
reward = "soap-abs"
[[curves]]
reward = "reirl-abs"
[[curves]]
reward = "reirlp-abs"
[[curves]]
reward = "bt-abs"
reuse = true
[[claims]]
text = "SOAP beats BT"
check = "greater"
args = { a = "soap", b = "bt" }
"""


def test_variant_curves_are_learned_from_the_same_sessions(tmp_path):
    from soaprl.experiments.config import BOULARIAS_REWARDS
    from soaprl.experiments.jobs import VARIANT_LEARNERS
    from soaprl.experiments.report import write_report
    from soaprl.experiments.sweep import teaching_jobs
    from soaprl.objectives.reward import LinearReward

    assert tuple(VARIANT_LEARNERS) == (*VARIANT_REWARDS, *BOULARIAS_REWARDS)
    path = tmp_path / "variants.toml"
    path.write_text(VARIANTS)
    cfg = load_config(path)  # variant rewards (and claims naming them) pass validation
    # Only the variants the curves name are learned; a paper-only config keeps its teaching key.
    (job,) = teaching_jobs(cfg, tmp_path).values()
    assert job["payload"]["variants"] == ["bt", "soap-abs", "reirl-abs", "reirlp-abs", "bt-abs"]
    paper = load_config(_small(tmp_path))
    assert all("variants" not in j["payload"] for j in teaching_jobs(paper, tmp_path).values())

    (res,) = run_sweep([cfg], tmp_path / "out", LocalExecutor(1))
    assert [c.curve.label for c in res.curves] == ["SOAP", "REIRL", "BT", "SOAP-abs", "REIRL-abs",
                                                   "REIRLp-abs", "BT-abs (reuse)"]
    assert all(c.steps.shape == (2, 12) and np.all(c.steps >= 1) for c in res.curves)
    t = res.teaching[0]
    assert set(t["rewards"]) == {"soap", "reirl", "reirlp", *VARIANT_REWARDS}
    rewards = {n: LinearReward.load(Path(t["dir"]) / f) for n, f in t["rewards"].items()}
    # Same sessions for all; the -abs rewards have the absorbing end, the paper's do not.
    assert len({tuple(r.sessions) for r in rewards.values()}) == 1
    assert {n for n, r in rewards.items() if r.horizon is not None} == {"soap-abs", "reirl-abs", "reirlp-abs",
                                                                         "bt-abs"}
    assert rewards["bt"].method == "bt" and rewards["bt"].config["green_light"] is True
    # Batch SOAP with the absorbing end: the paper's update, as the sessions were taught.
    assert rewards["soap-abs"].config["update"] == rewards["soap"].config.get("update", "paper")
    summary = write_report([res], tmp_path / "report", title="variants", seconds=1.0, backend="local")
    report = (tmp_path / "report" / "report.md").read_text()
    assert "| BT-abs (reuse) |" in report and summary["claims"] == 1
    header = next(ln for ln in report.splitlines() if ln.startswith("| teacher seed | episodes run 1"))
    assert header.endswith("| cosine | REIRL-abs | REIRLp-abs | cosine (abs) |")
