"""The absorbing end of episode, one notion for every learner (see `soaprl.objectives.reward`).

An episode of t_end steps under a step cap H is padded with H - t_end steps in an absorbing
state that has its own feature. Its feature sum is then

    Phi_abs(zeta) = [sum_t phi(s_t), H - t_end],

the last entry being the absorbing feature's count, weighted by ``w_abs`` like any other.
SOAP (online and batch), the preference perceptron, REIRL/REIRLp and Bradley-Terry all build
their feature sums with `episode_phi`;
[`LinearReward.step_weights`][soaprl.objectives.reward.LinearReward.step_weights] turns the learned (w, w_abs)
back into the per-step weights and return offset the RL engines use.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec, features_input
from soaprl.objectives.reward import check_absorbing_spec
from soaprl.trajectory import Session


def episode_phi(spec: RBFSpec, states: np.ndarray, horizon: int | None,
                actions: np.ndarray | None = None) -> np.ndarray:
    """Phi(zeta) = sum_t phi(s_t) (phi(s_t, a_t) for features that read the action), with the
    absorbing count H - t_end appended when ``horizon`` is set."""
    phi = spec.summed(features_input(spec, states, actions))
    if horizon is None:
        return phi
    return np.append(phi, float(max(int(horizon) - len(states), 0)))


def task_absorbing(task_name: str) -> bool:
    """The task's own setting (``Task.absorbing``); False for a task this soaprl does not know."""
    from soaprl.task import get_task

    try:
        return bool(get_task(task_name).absorbing)
    except SoaprlError:
        return False


def sessions_horizon(sessions: Sequence[Session]) -> int:
    """H of the sessions: the step cap they recorded, else the task's, else the longest episode."""
    recorded = {s.config.get("horizon") for s in sessions} - {None}
    if len(recorded) > 1:
        raise SoaprlError(f"sessions taught under different step caps {sorted(recorded)}; "
                          "an absorbing end needs one horizon")
    longest = max(ep.length for s in sessions for ep in s.episodes)
    if recorded:
        return max(int(recorded.pop()), longest)
    from soaprl.task import get_task

    try:
        cap = get_task(sessions[0].task).max_steps
    except SoaprlError:
        cap = None
    return max(int(cap), longest) if cap else longest


def resolve_horizon(sessions: Sequence[Session], spec: RBFSpec, setting: bool | None) -> int | None:
    """The absorbing horizon a learner uses, or None for the paper's feature sums.

    ``setting`` True/False chooses; None follows what the sessions recorded (``absorbing`` in
    their config, written by the teaching loop), else the task's ``absorbing`` attribute.
    """
    if setting is None:
        recorded = {s.config.get("absorbing") for s in sessions} - {None}
        setting = bool(recorded.pop()) if len(recorded) == 1 else task_absorbing(sessions[0].task)
    if not setting:
        return None
    check_absorbing_spec(spec)
    return sessions_horizon(sessions)


def split_weights(w: np.ndarray, horizon: int | None) -> tuple[np.ndarray, float | None]:
    """(w over the features, w_abs) of a learned vector over `episode_phi`'s entries."""
    w = np.asarray(w, dtype=np.float64)
    if horizon is None:
        return w, None
    return w[:-1].copy(), float(w[-1])
