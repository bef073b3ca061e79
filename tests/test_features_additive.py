"""Additive per-dimension RBFs: the numba kernel equals the plain definition, the size grows
linearly with the state, JSON round-trips, task files and the generic rollout take them."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, rbf_reference


def _spec(d: int, *, normalized: bool = True, periodic: bool = False) -> RBFSpec:
    return RBFSpec.grid(range(d), [-1.0] * d, [1.0] * d, [5] * d, d, additive=True,
                        normalized=normalized, periodic=[periodic] + [False] * (d - 1))


@pytest.mark.parametrize("normalized", [True, False])
@pytest.mark.parametrize("periodic", [True, False])
def test_the_kernel_equals_the_reference(normalized, periodic):
    spec = _spec(6, normalized=normalized, periodic=periodic)
    rng = np.random.default_rng(0)
    states = rng.uniform(-1.5, 1.5, size=(50, 6))
    batch = spec.batch(states)
    for s, row in zip(states, batch, strict=True):
        np.testing.assert_allclose(spec(s), rbf_reference(spec, s), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(row, spec(s))
    if normalized:
        np.testing.assert_allclose(batch.sum(axis=1), 1.0)


def test_size_grows_linearly_and_json_round_trips():
    assert _spec(10).n_features == 50
    with pytest.raises(SoaprlError, match="9,765,625 features"):  # the grid: 5^10
        RBFSpec.grid(range(10), [-1.0] * 10, [1.0] * 10, [5] * 10, 10, additive=False)
    spec = _spec(6)
    again = RBFSpec.from_json(spec.to_json())
    assert again.same_as(spec) and again.additive
    assert "additive" not in RBFSpec.grid([0], [0.0], [1.0], [3], 1).to_dict()  # old hashes kept
    with pytest.raises(SoaprlError, match="additive"):
        RBFSpec.from_dict({**spec.to_dict(), "additive": "yes"})


def test_far_outside_falls_back_to_the_nearest_centre():
    spec = _spec(2)
    f = spec(np.array([1e6, 0.0]))
    assert f[4] == pytest.approx(0.5) and f[:4].sum() == 0.0 and f.sum() == pytest.approx(1.0)


def test_a_task_file_teaches_and_trains_on_additive_features(tmp_path):
    from soaprl.rl.gym_rollout import GymRollout
    from soaprl.task import get_task
    from tests.test_taskfile import BASE, _write

    text = BASE.replace("counts = [3, 3, 5]", "counts = [3, 3, 5]\nadditive = true")
    task = get_task(_write(tmp_path, text))
    spec = task.policy_features()
    assert spec.additive and spec.n_features == 11
    theta = np.random.default_rng(1).normal(size=spec.n_features)
    out = GymRollout(task).run(theta, record=True)
    # The compiled step's actions are the Python policy's: replay them through the env.
    from soaprl.policy import LinearPolicy

    policy = LinearPolicy(spec, theta[None, :], low=-1.0, high=1.0)
    env = task.make_env()
    s, _ = env.reset()
    for t in range(out.steps):
        np.testing.assert_allclose(out.states[t], s, atol=1e-6)  # float32 observations
        s, *_ = env.step(policy.predict(s))
