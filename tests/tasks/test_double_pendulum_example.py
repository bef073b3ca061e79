"""examples/double_pendulum: the task file loads, its LQR teacher balances, the normalized step
teaches it (a short check; the full measurement is benchmarks/scale_tasks.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from soaprl.task import get_task  # noqa: E402
from soaprl.teachers.base import preset  # noqa: E402

TASK = Path(__file__).resolve().parents[2] / "examples" / "double_pendulum" / "double_pendulum.toml"


def test_the_task_file_and_its_lqr_teacher():
    task = get_task(str(TASK))
    spec = task.policy_features()
    assert spec.additive and spec.n_features == 66 and spec.state_size == 6
    assert task.dt == pytest.approx(0.02) and task.max_steps == 1000
    assert task.coach["step_rule"] == "normalized" and task.green_light_alone
    for seed in (0, 5):
        env = task.make_env(seed=seed)
        teacher = task.make_teacher(preset("oracle"), np.random.default_rng(0), env)
        s, _ = env.reset()
        steps = 0
        while True:
            s, _, terminated, truncated, _ = env.step(teacher.controller(s))
            steps += 1
            if terminated or truncated:
                break
        assert not terminated and steps == 1000


def test_a_few_corrected_episodes_make_the_policy_hold_longer(tmp_path):
    import soaprl

    r = soaprl.teach(str(TASK), teacher="noisy", seed=2, session=tmp_path / "s.db", max_episodes=12)
    lengths = [ep.length for ep in r.session.episodes]
    assert max(lengths[-4:]) > 2 * max(lengths[:2]), lengths
    assert r.alone is not None and len(r.alone.starts) == 4
