"""The one policy-search loop: ask, roll out, tell, and evaluate the mean policy every k episodes.

Every task's RL goes through `run_policy_search`, as every SB3 algorithm goes through
its base class's ``learn()``: only the `Rollout` (compiled
cart-pole, the arm, the generic gymnasium one) and the `PolicySearch`
change. Two learning curves come out: the executed exploration rollouts, and the mean policy
evaluated without exploration at episodes 0, k, 2k, ..., n. Rollouts are deterministic, so the
evaluations draw nothing from ``rng`` and leave the executed curve unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.rl.rollout import Rollout
from soaprl.rl.search import PolicySearch, tell


@dataclass(frozen=True)
class SearchCurves:
    """Both learning curves of one run and where the search ended."""

    steps: np.ndarray
    """(episodes,) length of each executed rollout."""
    returns: np.ndarray
    """(episodes,) its return under the optimized reward."""
    env_returns: np.ndarray
    """(episodes,) its return under the env's own reward."""
    measured_returns: np.ndarray | None
    """(episodes,) its return under the rollout's second reward, if it scores one."""
    eval_episodes: np.ndarray
    """Episodes done before each evaluation of the mean policy (0, k, 2k, ..., episodes)."""
    eval_steps: np.ndarray
    """Length of the mean policy's episode at those points."""
    eval_returns: np.ndarray
    """Its return under the optimized reward."""
    eval_env_returns: np.ndarray
    """Its return under the env's own reward."""
    final_theta: np.ndarray
    """The search's mean at the end."""
    restarts: int
    """How often the search restarted."""


def evaluation_points(episodes: int, every: int) -> list[int]:
    """0, every, 2 every, ..., and the last episode count."""
    if every < 1:
        raise SoaprlError(f"eval_every must be >= 1, got {every}")
    return sorted({0, *range(every, episodes + 1, every), episodes})


def run_policy_search(
    rollout: Rollout,
    search: PolicySearch,
    episodes: int,
    rng: np.random.Generator,
    *,
    eval_every: int = 10,
    roll_out_start: bool = False,
) -> SearchCurves:
    """Run ``episodes`` exploration rollouts of ``search`` on ``rollout``; both curves.

    With ``roll_out_start`` the first episode rolls out the start (the search's mean) without
    exploration and tells the search its return like any other, so samples that do worse
    cannot pull the mean away from a good start. Reuse runs have it on by default (the reuse
    protocol, `soaprl.rl.training.TrainConfig.start_rolled_out`), and start with less
    exploration (`reuse_exploration`).
    """
    if episodes < 1:
        raise SoaprlError(f"episodes must be >= 1, got {episodes}")
    n = int(episodes)
    steps = np.zeros(n, dtype=np.int64)
    returns = np.zeros(n)
    env_returns = np.zeros(n)
    measured: np.ndarray | None = None
    eval_at = evaluation_points(n, eval_every)
    e_steps = np.zeros(len(eval_at), dtype=np.int64)
    e_returns = np.zeros(len(eval_at))
    e_env = np.zeros(len(eval_at))
    k = 0
    for episode in range(n + 1):
        if k < len(eval_at) and eval_at[k] == episode:
            out = rollout.run(search.mean)
            e_steps[k], e_returns[k], e_env[k] = out.steps, out.ret, out.measure
            k += 1
        if episode == n:
            break
        theta = search.mean.copy() if roll_out_start and episode == 0 else search.ask(rng)
        out = rollout.run(theta)
        tell(search, theta, out.ret, out.terminated, out.member_returns)
        steps[episode], returns[episode], env_returns[episode] = out.steps, out.ret, out.measure
        if out.measured_return is not None:
            if measured is None:
                measured = np.zeros(n)
            measured[episode] = out.measured_return
    return SearchCurves(
        steps=steps, returns=returns, env_returns=env_returns, measured_returns=measured,
        eval_episodes=np.asarray(eval_at, dtype=np.int64), eval_steps=e_steps,
        eval_returns=e_returns, eval_env_returns=e_env, final_theta=search.mean.copy(),
        restarts=int(getattr(search, "restarts", 0)),
    )
