"""Transfer scenarios of the cart-pole study (paper section IV-A), by name.

``nominal`` is the situation of the second teaching run (the run whose policy and chained SOAP
reward the RL stage reuses): nominal dynamics, s0 = [0, 0, 0, -0.6]. The others change the
initial state or the masses so that the taught policy fails early there. The start states
were chosen by measuring real taught policies (the ``noisy`` teacher, the paper's two chained
runs, teacher seeds 0-4); the numbers are in docs/rl.md. With this LQR-based simulated teacher
a doubled pole mass alone does not break the taught policy (it still balances 5000 steps from
the nominal start for 4 of 5 seeds), so ``heavy-pole`` also starts with the pole's kick
mirrored and larger, where every measured taught policy falls within 45 steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from soaprl.envs.cartpole import DEFAULT_MAX_STEPS, PAPER_INIT_STATES, ContinuousCartPoleEnv
from soaprl.envs.cartpole_physics import CartPoleParams
from soaprl.errors import SoaprlError


@dataclass(frozen=True)
class Scenario:
    """A named cart-pole situation: a fixed initial state and scaled physical parameters."""

    name: str
    """Name used on the command line and in results."""
    description: str
    """One line for listings and docs."""
    init_state: tuple[float, float, float, float]
    """s0 = (x, xdot, theta, thetadot) of every episode."""
    param_factors: dict[str, float] = field(default_factory=dict)
    """Multipliers of :class:`CartPoleParams` fields, e.g. ``{"masspole": 2.0}``."""

    def params(self, base: CartPoleParams | None = None) -> CartPoleParams:
        """The physical parameters of this scenario."""
        return (base or CartPoleParams()).scaled(**self.param_factors)

    def make_env(self, max_steps: int = DEFAULT_MAX_STEPS, **kwargs: Any) -> ContinuousCartPoleEnv:
        """A gymnasium env of this scenario (fixed initial state)."""
        return ContinuousCartPoleEnv(
            self.params(), max_steps=max_steps, init_state=self.init_state, **kwargs
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (recorded with every result)."""
        return {
            "name": self.name,
            "init_state": list(self.init_state),
            "param_factors": dict(self.param_factors),
            "params": self.params().to_dict(),
        }


_NOMINAL = tuple(float(v) for v in PAPER_INIT_STATES[1])

SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario(
            "nominal",
            "the second teaching run's conditions: s0 = [0, 0, 0, -0.6], nominal masses",
            _NOMINAL,
        ),
        Scenario(
            "cart-position",
            "cart starts at x = -2.0 m (near the -2.4 m limit), otherwise nominal",
            (-2.0, 0.0, 0.0, -0.6),
        ),
        Scenario(
            "cart-velocity",
            "cart starts moving at xdot = -1.5 m/s, otherwise nominal",
            (0.0, -1.5, 0.0, -0.6),
        ),
        Scenario(
            "heavy-pole",
            "pole mass doubled (0.2 kg); s0 = [0, 0, 0, 0.8] (the kick mirrored and larger)",
            (0.0, 0.0, 0.0, 0.8),
            {"masspole": 2.0},
        ),
        Scenario(
            "heavy-cart",
            "cart mass doubled (2 kg); nominal s0",
            _NOMINAL,
            {"masscart": 2.0},
        ),
    )
}


def scenario_names() -> tuple[str, ...]:
    """Names of the known scenarios."""
    return tuple(SCENARIOS)


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``, or a one-line error listing the known ones."""
    if name not in SCENARIOS:
        raise SoaprlError(f"unknown scenario {name!r}; choose from {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def init_state_array(scenario: Scenario) -> np.ndarray:
    """The scenario's s0 as a float64 array."""
    return np.asarray(scenario.init_state, dtype=np.float64)
