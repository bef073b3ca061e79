"""The two kinds of sweep job: a teaching stage and one RL run. Top-level, JSON in and out.

A job's payload holds everything that decides its numbers (and so its key); ``files`` holds
where to read and write, which does not change the numbers.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

REWARD_NAMES_LEARNED = ("soap", "reirl", "reirlp")


def teaching_payload(task: str, teacher: str, seed: int, init_states, max_episodes) -> dict[str, Any]:  # noqa: ANN001
    """The payload of one teaching stage (chained SOAP runs of one teacher seed)."""
    return {
        "kind": "teach",
        "task": task,
        "teacher": teacher,
        "seed": int(seed),
        "init_states": [list(map(float, s)) for s in init_states],
        "max_episodes": [int(m) for m in max_episodes],
    }


def run_teaching(job: dict[str, Any]) -> dict[str, Any]:
    """Teach the chained runs, then learn REIRL and REIRLp from all of them; save the rewards."""
    from soaprl.objectives.learners import get_learner
    from soaprl.task import get_task
    from soaprl.teaching import TeachConfig, teach

    t0 = time.time()
    p, out = job["payload"], Path(job["files"]["out"])
    # Work in a private directory and move it into place at the end: a killed job leaves no
    # half-written stage, and two sweeps teaching the same stage never touch each other's files.
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=_mkdir(out.parent)))
    task = get_task(p["task"])
    reward, sessions, episodes, solved = None, [], [], []
    for run, (s0, budget) in enumerate(zip(p["init_states"], p["max_episodes"], strict=True), start=1):
        cfg = TeachConfig(task=p["task"], teacher=p["teacher"], seed=p["seed"], max_episodes=budget,
                          env_options={"init_state": tuple(s0)})
        r = teach(cfg, work / f"run{run}.db", init_reward=reward)
        reward = r.reward
        sessions.append(r.session)
        episodes.append(len(r.session.episodes))
        solved.append(bool(r.solved))
    rewards = {"soap": reward}
    for name in ("reirl", "reirlp"):
        rewards[name] = get_learner(name).learn(sessions, task.reward_features())
    files = {}
    for name, rw in rewards.items():
        files[name] = str(rw.save(work / f"reward-{name}.json").name)
    try:
        os.rename(work, out)
    except OSError:
        # Already there: an earlier or concurrent run of this same deterministic job.
        shutil.rmtree(work, ignore_errors=True)
    return {
        "episodes": episodes,
        "solved": solved,
        "rewards": files,
        "policy_session": f"run{len(sessions)}.db",
        "session_hashes": [s.content_hash for s in sessions],
        "seconds": time.time() - t0,
    }


def _mkdir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    return path


def train_payload(
    *, task: str, reward: str, reward_hash: str | None, teacher_seed: int, scenario: str, reuse: bool,
    episodes: int, method: str, eval_every: int, seed: list[int], policy_hash: str | None,
) -> dict[str, Any]:
    """The payload of one RL run."""
    return {
        "kind": "train", "task": task, "reward": reward, "reward_hash": reward_hash,
        "teacher_seed": teacher_seed, "scenario": scenario, "reuse": reuse,
        "policy_hash": policy_hash if reuse else None, "episodes": episodes, "method": method,
        "eval_every": eval_every, "seed": seed,
    }


def run_train(job: dict[str, Any]) -> dict[str, Any]:
    """One RL run: returns per-episode steps balanced and returns, and the evaluations."""
    from soaprl.experiments.rl_adapter import train_one

    return train_one(job["payload"], job["files"])
