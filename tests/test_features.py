"""RBF grids: the separable kernel equals the plain definition; specs round-trip."""

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, rbf_into, rbf_reference
from soaprl.tasks.cartpole.features import cartpole_policy_features


def test_separable_equals_reference_and_normalizes():
    spec = cartpole_policy_features()
    rng = np.random.default_rng(0)
    for s in rng.uniform(-3, 3, size=(50, 4)):
        f = spec(s)
        np.testing.assert_allclose(f, rbf_reference(spec, s), rtol=1e-10, atol=1e-15)
        assert f.sum() == pytest.approx(1.0)
    assert spec.n_features == 256


def test_kernel_equals_its_python_twin_on_uneven_grid():
    spec = RBFSpec.grid((2, 0), (-1, -2), (1, 2), (3, 5), state_size=3, normalized=False)
    dims, centers, counts, widths = spec.kernel_arrays()
    s = np.array([0.3, 9.0, -0.2])
    a, b = np.empty(15), np.empty(15)
    rbf_into(s, dims, centers, counts, widths, False, a)
    rbf_into.py_func(s, dims, centers, counts, widths, False, b)
    np.testing.assert_allclose(a, b, rtol=1e-14)
    np.testing.assert_allclose(a, rbf_reference(spec, s), rtol=1e-12)


def test_batch_and_sum():
    spec = cartpole_policy_features()
    states = np.random.default_rng(1).normal(size=(7, 4))
    batch = spec.batch(states)
    np.testing.assert_allclose(batch[3], spec(states[3]))
    np.testing.assert_allclose(spec.summed(states), batch.sum(0))


def test_far_states_stay_finite():
    spec = cartpole_policy_features()
    f = spec(np.array([1e6, -1e6, 50.0, 0.0]))
    assert np.all(np.isfinite(f)) and f.sum() == pytest.approx(1.0)


def test_json_round_trip():
    spec = cartpole_policy_features()
    again = RBFSpec.from_json(spec.to_json())
    assert again == spec and again.same_as(spec)


@pytest.mark.parametrize(
    "bad", [{"dims": [5], "centers": [[0.0]], "widths": [1.0], "state_size": 4},
            {"dims": [0], "centers": [[0.0]], "widths": [-1.0], "state_size": 4},
            {"dims": [0], "state_size": 4}, {"kind": "fourier"}],
)
def test_malformed_specs(bad):
    with pytest.raises(SoaprlError):
        RBFSpec.from_dict(bad)
