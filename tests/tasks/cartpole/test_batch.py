"""Runs multiplexed onto lanes equal the per-run path (run_training) for the same seeds."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from soaprl.features import RBFSpec
from soaprl.objectives.reward import LinearReward
from soaprl.rl.training import TrainConfig, run_training, run_training_many
from soaprl.tasks.cartpole import batch as batch_mod
from soaprl.tasks.cartpole.batch import run_training_batch
from soaprl.tasks.cartpole.features import cartpole_reward_features
from tests.rl.helpers import lqr_theta


def _learned() -> dict:
    # A shaped reward on the policy grid (upright, centred: high), like a learned one.
    spec = cartpole_reward_features()
    centers = np.array(np.meshgrid(*spec.centers, indexing="ij")).reshape(4, -1).T
    w = 1.0 - np.abs(centers[:, 2]) / 0.2 - 0.3 * np.abs(centers[:, 0]) / 1.5
    return LinearReward(spec, w, "cartpole").to_dict()


def _assert_same(got, want) -> None:  # noqa: ANN001
    assert [g.run_index for g in got] == [w.run_index for w in want]
    for g, w in zip(got, want, strict=True):
        assert g.key == w.key
        np.testing.assert_array_equal(g.steps, w.steps)
        np.testing.assert_allclose(g.returns, w.returns, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(g.env_returns, w.env_returns)
        np.testing.assert_array_equal(g.eval_episodes, w.eval_episodes)
        np.testing.assert_array_equal(g.eval_steps, w.eval_steps)
        np.testing.assert_allclose(g.eval_returns, w.eval_returns, rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(g.eval_env_returns, w.eval_env_returns)
        np.testing.assert_allclose(g.final_theta, w.final_theta, rtol=1e-9, atol=1e-9)
        assert g.restarts == w.restarts


CONFIGS = {
    "power-baseline": TrainConfig(episodes=150, eval_every=25, restart_patience=30),
    "power-learned-heavy-pole": TrainConfig(scenario="heavy-pole", reward=_learned(), reward_name="shaped",
                                            episodes=120, eval_every=40),
    "cem-learned": TrainConfig(method="cem", reward=_learned(), reward_name="shaped", episodes=120,
                               eval_every=30, restart_patience=40),
    "reuse-rolled-out-start": TrainConfig(scenario="cart-velocity", init_theta=tuple(lqr_theta()),
                                          episodes=60, eval_every=20, roll_out_start=True),
}


@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("engine", ["lanes", "scalar"])
def test_batch_equals_the_per_run_path(name: str, engine: str, monkeypatch) -> None:  # noqa: ANN001
    monkeypatch.setattr(batch_mod, "NOISE_BLOCK", 17)  # several noise refills per run
    config = CONFIGS[name]
    runs = [0, 3, 1, 7, 2] if engine == "lanes" else [3, 1]
    got = run_training_batch(config, runs, engine=engine)
    want = [run_training(config, i) for i in runs]
    _assert_same(got, want)


def test_another_reward_grid_runs_on_the_scalar_engine() -> None:
    other = RBFSpec.grid((0, 2), (-2.0, -0.2), (2.0, 0.2), (5, 3), 4)
    w = np.random.default_rng(0).normal(size=other.n_features)
    config = TrainConfig(reward=LinearReward(other, w, "cartpole").to_dict(), reward_name="other",
                         episodes=40, eval_every=10)
    with pytest.raises(Exception, match="does not run on lanes"):
        run_training_batch(config, [0], engine="lanes")
    _assert_same(run_training_batch(config, [0, 1]), [run_training(config, i) for i in (0, 1)])


def test_the_task_offers_its_batch_path_to_the_core() -> None:
    config = TrainConfig(episodes=30, eval_every=10)
    _assert_same(run_training_many(config, [2, 0]), [run_training(config, i) for i in (2, 0)])
    assert run_training_many(config, []) == []


def test_noise_blocks_are_the_per_episode_draws() -> None:
    a = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(3,)))
    b = np.random.default_rng(np.random.SeedSequence(0, spawn_key=(3,)))
    block = a.standard_normal((5, 256))
    np.testing.assert_array_equal(block, np.stack([b.standard_normal(256) for _ in range(5)]))


def _host_has_avx512() -> bool:
    import llvmlite.binding as llvm

    return "+avx512f" in llvm.get_host_cpu_features().flatten().split(",")


@pytest.mark.slow
@pytest.mark.skipif(not _host_has_avx512() and not os.environ.get("SOAPRL_TEST_AVX2"),
                    reason="this CPU has no AVX-512: the whole suite already runs AVX2-only "
                           "(SOAPRL_TEST_AVX2=1 runs it anyway)")
def test_avx2_only_target_agrees_in_a_subprocess() -> None:
    # Another CPU model for numba (its own cache entries, compiled afresh: ~100 s once):
    # AVX2, no AVX-512, on a host that has AVX-512.
    code = (
        "import numpy as np\n"
        "from soaprl.tasks.cartpole.selftest import workload, run_lanes, run_single, agree, lanes_choice\n"
        "wl = workload(20)\n"
        "assert agree(run_lanes(wl)[:3], run_single(wl))\n"
        "print('choice', lanes_choice())\n"
    )
    env = {**os.environ, "NUMBA_CPU_NAME": "haswell", "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "choice" in out.stdout


def test_runs_of_several_configs_share_one_lane_batch() -> None:
    from soaprl.tasks.cartpole.batch import run_training_pairs

    pairs = [(CONFIGS["power-baseline"], 4), (CONFIGS["cem-learned"], 2),
             (CONFIGS["reuse-rolled-out-start"], 0), (CONFIGS["power-learned-heavy-pole"], 5),
             (CONFIGS["power-baseline"], 1)]
    got = run_training_pairs(pairs, engine="lanes")
    _assert_same(got, [run_training(c, i) for c, i in pairs])
