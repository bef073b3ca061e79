"""The robustness-study harness at its smallest: every stage runs, the output is whole, a re-run resumes."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from soaprl.errors import SoaprlError
from soaprl.executors import LocalExecutor
from soaprl.experiments.robustness import (
    StudyConfig,
    canonical_teacher,
    learner_setting,
    plot,
    resolve_reward,
    run_study,
    table,
)

PENDULUM = str(Path(__file__).resolve().parents[2] / "examples" / "pendulum" / "pendulum.toml")


def test_a_tiny_study_runs_every_stage_and_resumes(tmp_path: Path) -> None:
    cfg = StudyConfig(task=PENDULUM, teaching_runs=({"max_episodes": 60},),
                      conditions=("mistake-0", "bpref-oracle", "mistake-20"), seeds=1,
                      learners=("soap-paper", "reirl"), episodes=3)
    summary = run_study(cfg, tmp_path, LocalExecutor(1))
    on_disk = json.loads((tmp_path / "robustness.json").read_text())
    assert on_disk["format"] == 2 and on_disk["engine_version"] == summary["engine_version"]
    assert on_disk["config"]["learners"] == ["soap-paper", "reirl"] and on_disk["task"] == "pendulum"
    absorbing = [a for _, a in map(tuple, summary["unsupported"])]
    per_stage = 2 * (1 + 2 * 2 - len(absorbing))  # starts x (baseline + learners x absorbing)
    rows = summary["rows"]
    assert len(rows) == 3 * per_stage
    assert {r["condition"] for r in rows} == {"mistake-0", "bpref-oracle", "mistake-20"}
    # The oracle and mistake-0 teachers are one teaching job: their cells agree.
    same = {(r["reward"], r["absorbing"], r["start"]): r["env_return"]
            for r in rows if r["condition"] == "mistake-0"}
    assert all(same[(r["reward"], r["absorbing"], r["start"])] == r["env_return"]
               for r in rows if r["condition"] == "bpref-oracle")
    # 3 episodes from the taught swing-up keep it under the env's reward; from zero they do not.
    verdict = {(r["condition"], r["reward"], r["start"]): r["solved"] for r in rows if not r["absorbing"]}
    assert verdict[("mistake-0", "baseline", "reuse")] and not verdict[("mistake-0", "baseline", "scratch")]
    assert all(0.0 <= s["share"] <= 1.0 and s["sessions"] == 1 for s in summary["shares"])
    assert on_disk["config"]["variants"] == {"soap-paper": {"learner": "soap", "options": {
        "update": "paper", "green_light": False}}}
    assert plot(summary, tmp_path / "fig.png").stat().st_size > 0
    lines = table(summary).splitlines()
    assert lines[0].startswith("| reward | absorbing | scratch mistake-0") and len(lines) == 2 + 1 + 2 * 2
    assert lines[2].startswith("| baseline | - |") and lines[2].endswith(" |")
    again = run_study(cfg, tmp_path, LocalExecutor(1))
    assert again["rows"] == rows


def test_the_default_rows_are_five_learners_with_soap_and_bt_in_both_settings() -> None:
    from soaprl.objectives.learners import RECOMMENDED_SOAP, learner_names

    rows = StudyConfig(task="cartpole").learner_list
    assert {resolve_reward(r)[0] for r in rows} == set(learner_names())
    assert resolve_reward("soap-robust")[1] == RECOMMENDED_SOAP
    assert resolve_reward("soap-paper")[1]["update"] == "paper"
    assert resolve_reward("bt-green", {"l2": 0.5}) == ("bt", {"green_light": True, "l2": 0.5})
    assert resolve_reward("reirl") == ("reirl", {})


def test_settings_are_checked_and_forwarded() -> None:
    assert canonical_teacher("bpref-oracle") == "oracle"
    assert canonical_teacher("mistake-10") == canonical_teacher("bpref-mistake")
    with pytest.raises(SoaprlError, match="unknown teacher condition"):
        StudyConfig(task="cartpole", conditions=("grumpy",))
    with pytest.raises(SoaprlError, match="unknown learner"):
        _ = StudyConfig(task="cartpole", learners=("magic",)).learner_list


@dataclass(frozen=True)
class _AbsorbingConfig:
    absorbing: bool | None = None
    l2: float = 1.0


class _AbsorbingLearner:
    """A stand-in for a learner with the absorbing setting (the merged ones have it)."""

    name = "with-absorbing"

    def __init__(self, config: _AbsorbingConfig | None = None) -> None:
        self.config = config or _AbsorbingConfig()


@dataclass(frozen=True)
class _PlainConfig:
    l2: float = 1.0


class _PlainLearner:
    """A learner without the absorbing setting."""

    name = "without"

    def __init__(self, config: _PlainConfig | None = None) -> None:
        self.config = config or _PlainConfig()


def test_the_absorbing_setting_reaches_a_learner_that_has_it(monkeypatch) -> None:
    from soaprl.objectives import learners

    monkeypatch.setitem(learners._REGISTRY, "with-absorbing", f"{__name__}:_AbsorbingLearner")
    assert learner_setting("with-absorbing", True, {"l2": 2.0}) == {"l2": 2.0, "absorbing": True}
    assert learner_setting("with-absorbing", False) == {"absorbing": False}
    monkeypatch.setitem(learners._REGISTRY, "without", f"{__name__}:_PlainLearner")
    assert learner_setting("without", True) is None  # no such setting: no absorbing variant
    assert learner_setting("without", False) == {}
    assert learners.get_learner("with-absorbing", {"absorbing": True}).config.absorbing is True


def test_a_compiled_verdict_judges_as_the_env_loop_does(tmp_path: Path) -> None:
    # The cart-pole's verdicts run on its compiled rollout; the env loop (the path of tasks
    # without one) must reach the same verdict, length and return on the same policies.
    import numpy as np

    from soaprl.experiments.robustness import run_verdict
    from soaprl.task import get_task
    from soaprl.tasks.cartpole.env import PAPER_INIT_STATES
    from soaprl.teaching import TeachConfig, teach

    task = get_task("cartpole")
    n = task.policy_features().n_features
    rng = np.random.default_rng(3)
    start = list(PAPER_INIT_STATES[1])
    taught = teach(TeachConfig(teacher="oracle", seed=0, max_episodes=60, env_options={"init_state": start}),
                   tmp_path / "s.db")
    assert taught.solved
    thetas = [np.zeros(n), rng.normal(0.0, 0.5, n), taught.session.policy_theta.reshape(-1)]
    payload = {"kind": "soaprl.experiments.robustness:run_verdict", "task": "cartpole", "task_hash": None,
               "env_options": {"init_state": start},
               "thetas": [t.tolist() for t in thetas]}
    by_env = run_verdict({"payload": payload})["verdicts"]
    compiled = run_verdict({"payload": {**payload, "rollout": "compiled"}})["verdicts"]
    assert compiled == by_env
    assert [v["solved"] for v in compiled] == [False, False, True]


def test_a_compiled_rollout_that_records_other_states_falls_back_to_the_env() -> None:
    # The arm's compiled rollout records full simulator states, not what its policy reads:
    # its verdicts step the env instead, with no error.
    import numpy as np

    from soaprl.experiments.robustness import run_verdict
    from soaprl.task import get_task

    task = get_task("visual-servo")
    n = task.policy_features().n_features * task.action_dim
    scenario = task.scenario(None)
    payload = {"kind": "soaprl.experiments.robustness:run_verdict", "task": "visual-servo", "task_hash": None,
               "env_options": dict(scenario.env_options), "thetas": [np.zeros(n).tolist()]}
    assert (run_verdict({"payload": {**payload, "rollout": "compiled"}})["verdicts"]
            == run_verdict({"payload": payload})["verdicts"])


def test_zero_and_end_only_rewards_are_counted_apart_and_rows_round_trip(tmp_path) -> None:
    from soaprl.experiments.robustness import read_rows, reward_kind, shares, table, write_rows

    assert reward_kind(None) == "learned"
    assert reward_kind({"w": [0.0, 0.0]}) == "zero"
    assert reward_kind({"w": [0.0, 0.0], "absorbing": {"w": -0.3, "horizon": 10}}) == "end-only"
    assert reward_kind({"w": [0.0, 0.1]}) == "learned"
    rows = [{"condition": "mistake-0", "seed": s, "reward": "reirl", "absorbing": False, "start": "reuse",
             "solved": True, "length": 10, "env_return": 1.5, "reward_kind": kind,
             "taught_solved": True, "taught_episodes": [3, 4]}
            for s, kind in enumerate(["zero", "zero", "learned", "end-only"])]
    path = write_rows(rows, tmp_path / "rows.csv.gz")
    assert read_rows(path) == rows
    assert write_rows(rows, tmp_path / "again.csv.gz").read_bytes() == path.read_bytes()
    share = shares(rows)[0]
    assert share["by_kind"] == {"learned": [1, 1], "zero": [2, 2], "end-only": [1, 1]}
    summary = {"config": {"conditions": ["mistake-0"], "baseline": False, "learners": ["reirl"],
                          "starts": ["reuse"], "absorbing": [False]}, "shares": shares(rows)}
    text = table(summary)
    assert "reirl, of which: w = 0: every rollout ties | off | 2/2" in text
    assert "end-only" not in text.split("\n")[2]  # the reward's own row counts all sessions: 4/4
    assert "| reirl | off | 4/4 |" in text


def test_the_overview_sums_each_task_and_the_noisy_reuse_cells_and_names_the_zero_rewards() -> None:
    from soaprl.experiments.robustness import overview, shares

    def rows(solved: list[bool], kinds: list[str], condition: str, start: str) -> list[dict]:
        return [{"condition": condition, "seed": s, "reward": "reirl", "absorbing": False, "start": start,
                 "solved": ok, "length": 10, "env_return": 0.0, "reward_kind": kd,
                 "taught_solved": True, "taught_episodes": [3]}
                for s, (ok, kd) in enumerate(zip(solved, kinds, strict=True))]

    cfg = {"conditions": ["mistake-0", "mistake-20"], "baseline": False, "learners": ["reirl"],
           "starts": ["scratch", "reuse"], "absorbing": [False]}
    a = (rows([True, False], ["learned", "learned"], "mistake-0", "scratch")
         + rows([True, True], ["zero", "learned"], "mistake-0", "reuse")
         + rows([False, True], ["zero", "end-only"], "mistake-20", "reuse"))
    b = rows([True], ["learned"], "mistake-20", "reuse")
    text = overview({"a": {"config": cfg, "shares": shares(a)}, "b": {"config": cfg, "shares": shares(b)}},
                    noisy=["mistake-20"])
    head, _, row = text.strip().split("\n")
    assert head.split(" | ")[2:] == ["a scratch", "b scratch", "a reuse", "b reuse",
                                    "reuse, mistake-20, all tasks |"]
    # a's reuse: 3 of 4 solved, 3 sessions w = 0 of which 2 solved; b has no scratch cell.
    assert row == "| reirl | off | 1/2 |  | 3/4 [w = 0: 2/3] | 1/1 | 2/3 [w = 0: 1/2] |"


COMMITTED = Path(__file__).parents[2] / "docs/results/robustness"


@pytest.mark.parametrize("rows", sorted(COMMITTED.glob("*-rows.csv.gz")), ids=lambda p: p.name)
def test_every_committed_robustness_table_is_recomputed_from_its_rows(rows: Path) -> None:
    from soaprl.experiments.robustness import recompute

    stem = rows.name.removesuffix("-rows.csv.gz")
    summary, text = recompute(rows.with_name(f"{stem}.json"), rows)
    assert text == rows.with_name(f"{stem}.md").read_text()
    assert {r["reward_kind"] for r in summary["rows"]} <= {"learned", "zero", "end-only"}
