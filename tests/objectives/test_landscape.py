"""The reward landscape plot (surface and top view)."""

from __future__ import annotations

import numpy as np
import pytest

from soaprl.errors import SoaprlError
from soaprl.objectives.landscape import landscape_grid, resolve_dims, save_landscape
from soaprl.objectives.reward import LinearReward
from soaprl.tasks.cartpole.features import cartpole_reward_features


@pytest.fixture
def reward() -> LinearReward:
    spec = cartpole_reward_features()
    return LinearReward(spec, np.random.default_rng(0).normal(size=spec.n_features), "cartpole")


def test_writes_a_png(reward, tmp_path) -> None:
    out = save_landscape(reward, ["theta", "x"], tmp_path / "r.png", fixed={"thetadot": 0.5},
                         resolution=15)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_grid_holds_other_dims_fixed(reward) -> None:
    dims = resolve_dims(reward, ["theta", "x"])
    assert dims == (2, 0)
    gx, gy, r = landscape_grid(reward, dims, fixed={1: 0.3}, resolution=7)
    state = np.array([gy[2, 3], 0.3, gx[2, 3], 0.0])
    assert r[2, 3] == pytest.approx(reward(state))


def test_unknown_dimension(reward, tmp_path) -> None:
    with pytest.raises(SoaprlError, match="thetadot"):
        save_landscape(reward, ["phi", "x"], tmp_path / "r.png")
    with pytest.raises(SoaprlError):
        save_landscape(reward, ["x"], tmp_path / "r.png")
