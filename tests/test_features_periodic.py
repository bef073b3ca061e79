"""Periodic RBF dimensions: wrapped distances, the plain definition, unchanged non-periodic specs."""

import json

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, rbf_reference
from soaprl.tasks.cartpole.features import cartpole_policy_features

PI = np.pi


def _angle_grid() -> RBFSpec:
    return RBFSpec.grid((0, 1), (-PI, -8.0), (PI, 8.0), (8, 5), 2, periodic=(True, False))


def test_periodic_centers_do_not_repeat_the_wrap_point():
    spec = _angle_grid()
    c = np.asarray(spec.centers[0])
    assert len(c) == 8 and c[0] == pytest.approx(-PI) and c[-1] == pytest.approx(PI - 2 * PI / 8)
    assert spec.widths[0] == pytest.approx(2 * PI / 8)
    assert spec.periods == (2 * PI, 0.0)


@pytest.mark.parametrize("theta", [-3.1, -1.0, 0.0, 0.4, 3.0])
def test_features_wrap_around_and_match_the_plain_definition(theta):
    spec = _angle_grid()
    for s in ([theta, 1.5], [theta + 2 * PI, 1.5], [theta - 4 * PI, 1.5]):
        np.testing.assert_allclose(spec(np.array(s)), spec(np.array([theta, 1.5])), atol=1e-12)
        np.testing.assert_allclose(spec(np.array(s)), rbf_reference(spec, np.array(s)),
                                   rtol=1e-10, atol=1e-14)
    assert spec(np.array([theta, 1.5])).sum() == pytest.approx(1.0)


def test_just_below_pi_and_just_above_minus_pi_look_alike():
    spec = _angle_grid()
    a, b = spec(np.array([PI - 1e-6, 0.0])), spec(np.array([-PI + 1e-6, 0.0]))
    np.testing.assert_allclose(a, b, atol=1e-5)
    plain = RBFSpec.grid((0, 1), (-PI, -8.0), (PI, 8.0), (8, 5), 2)
    assert np.abs(plain(np.array([PI - 1e-6, 0.0])) - plain(np.array([-PI + 1e-6, 0.0]))).max() > 0.2


def test_batch_equals_single_states():
    spec = _angle_grid()
    states = np.random.default_rng(0).uniform([-10, -9], [10, 9], size=(30, 2))
    batch = spec.batch(states)
    for row, s in zip(batch, states, strict=True):
        np.testing.assert_array_equal(row, spec(s))


def test_non_periodic_specs_keep_their_json_and_numbers():
    spec = cartpole_policy_features()
    assert "periods" not in spec.to_dict()
    # Explicit zero periods are the same spec as none at all.
    same = RBFSpec(spec.dims, spec.centers, spec.widths, spec.state_size, spec.normalized,
                   spec.names, (0.0,) * len(spec.dims))
    assert same == spec and same.to_json() == spec.to_json()
    s = np.array([0.1, -0.3, 0.05, 0.2])
    np.testing.assert_array_equal(same(s), spec(s))


def test_periodic_json_round_trip():
    spec = _angle_grid()
    again = RBFSpec.from_json(spec.to_json())
    assert again == spec and again.same_as(spec)
    assert json.loads(spec.to_json())["periods"] == [2 * PI, 0.0]
    assert not again.same_as(RBFSpec.grid((0, 1), (-PI, -8.0), (PI, 8.0), (8, 5), 2))


def test_bad_periods_are_refused():
    with pytest.raises(SoaprlError, match="periods"):
        RBFSpec((0,), ((0.0, 1.0),), (1.0,), 1, periods=(-1.0,))
    with pytest.raises(SoaprlError, match="periods"):
        RBFSpec((0,), ((0.0, 1.0),), (1.0,), 1, periods=(1.0, 2.0))
