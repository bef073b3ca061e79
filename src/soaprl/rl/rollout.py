"""The `Rollout` seam: one episode of a flat policy-weight vector per call, any task.

Policy search (`soaprl.rl.loop`) only ever calls ``rollout.run(theta)``; tasks supply
compiled rollouts (the cart-pole's numba episode, the arm's) or use the generic gymnasium one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.policy import LinearPolicy
from soaprl.trajectory import Episode


@dataclass(frozen=True)
class EpisodeOutcome:
    """What one episode measured."""

    steps: int
    """Steps the episode lasted."""
    ret: float
    """Return under the reward being optimized."""
    terminated: bool
    """True when the episode ended by failure, not at the step cap (RL restarts use it)."""
    env_return: float | None = None
    """Return under the env's own (engineered) reward, the evaluation measure; None: ``steps``."""
    states: np.ndarray | None = None
    """Visited states s_0 .. s_{T-1}, when recorded."""
    measured_return: float | None = None
    """Return under a second reward the rollout scores alongside (None: none)."""
    member_returns: np.ndarray | None = None
    """(members,) returns under the optimized reward's ensemble members, when it has them
    (`soaprl.objectives.ensemble`; PoWER's ``consensus`` reads them)."""

    @property
    def measure(self) -> float:
        """The env's return (the number of steps where the env gives +1 per step)."""
        return float(self.steps if self.env_return is None else self.env_return)


@runtime_checkable
class Rollout(Protocol):
    """Runs one deterministic episode of flat policy parameters ``theta`` per call."""

    @property
    def n_params(self) -> int:
        """Length of the parameter vector ``run`` takes."""

    def run(self, theta: np.ndarray, *, record: bool = False) -> EpisodeOutcome:
        """One episode of the policy ``theta`` from the rollout's start state."""


def outcome_episode(outcome: EpisodeOutcome, policy: LinearPolicy) -> Episode:
    """A recorded rollout as the `Episode` a task's success test reads.

    Its states, the actions ``policy`` takes in them, no corrections, the env's return and
    whether it ended by failure. ``outcome`` must have been run with ``record=True``.
    """
    if outcome.states is None:
        raise SoaprlError("the rollout was not recorded (run it with record=True)")
    states = np.asarray(outcome.states, dtype=np.float64)
    actions = np.clip(policy.spec.batch(states) @ policy.theta.T, policy.low, policy.high)
    return Episode(index=0, states=states, actions=actions,
                   corrections=np.zeros(actions.shape, dtype=np.int8),
                   baseline_return=outcome.measure, terminated=outcome.terminated)


def kernel_grid(spec: RBFSpec) -> tuple[np.ndarray, ...]:
    """(dims, centers, counts, 1 / widths, steps) of a grid for `soaprl.rl.grid_kernels`.

    ``steps[i] = (h, exp(-h^2))`` with h the center spacing over the width when dimension i's
    centers are evenly spaced and increasing (the kernel then takes a two-exp recurrence),
    else (0, 0).
    """
    if spec.periods:  # the compiled grids measure plain distances (rbf_periodic_into wraps)
        raise SoaprlError("a compiled grid kernel cannot take periodic RBF dimensions")
    if spec.additive:
        raise SoaprlError("a compiled grid kernel takes a tensor grid, not additive features")
    dims, centers, counts, widths = spec.kernel_arrays()
    steps = np.zeros((len(spec.dims), 2))
    for i, c in enumerate(spec.centers):
        d = np.diff(np.asarray(c, dtype=np.float64))
        if d.size and d[0] > 0 and np.allclose(d, d[0], rtol=1e-12, atol=0.0):
            h = d[0] / widths[i]
            steps[i] = (h, np.exp(-h * h))
    return dims, centers, counts, 1.0 / widths, steps


