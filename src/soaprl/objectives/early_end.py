"""Does a learned reward pay more for ending an episode early than for going on?

Over the states a session visited, a step pays r(s) = w . phi(s); ending the episode pays,
per remaining step, the absorbing weight w_abs (0 without an absorbing end: the episode's
return simply stops growing). When the mean r over the visited states is below that, RL
under the reward is better off failing at once than doing what was taught, which matters
only on a task whose episodes can end early (some taught episode terminated) and where the
taught behaviour goes on (a session's last, taught episode did not end early): on a task
where the episode ends at the goal (mountain car), ending early is what was taught.

`early_end_check` measures it when a reward is learned (the numbers go into the reward's
``config["early_end"]``, so ``inspect`` and ``train`` can say it from the file alone);
`early_end_warning` is the one line ``teach``, ``learn-reward``, ``inspect`` and ``train``
print.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session


def early_end_check(reward: LinearReward, sessions: Sequence[Session]) -> dict[str, Any]:
    """Reward per step over the sessions' visited states against the reward of having ended."""
    states = np.concatenate([np.asarray(ep.states, dtype=np.float64)
                             for s in sessions for ep in s.episodes])
    actions = np.concatenate([np.asarray(ep.actions, dtype=np.float64).reshape(ep.length, -1)
                              for s in sessions for ep in s.episodes])
    r = reward.batch(states, actions if reward.spec.action_size else None)
    end = reward.scale * reward.w_abs if reward.absorbing else 0.0
    return {
        "can_end_early": any(ep.terminated for s in sessions for ep in s.episodes)
        and any(not s.episodes[-1].terminated for s in sessions),
        "visited_states": int(len(states)),
        "visited_mean": float(r.mean()),
        "visited_max": float(r.max()),
        "share_below_end": float(np.mean(r < end)),
        "end_value": float(end),
        "absorbing": reward.absorbing,
    }


def early_end_warning(reward: LinearReward, sessions: Sequence[Session] | None = None) -> str | None:
    """One line when ``reward`` pays more for ending early than for going on, else None.

    Measured over ``sessions`` when given, else read from the reward's recorded check (None
    when it has none, e.g. a reward file written before the check existed).
    """
    check = early_end_check(reward, sessions) if sessions else reward.config.get("early_end")
    if not isinstance(check, dict) or not check.get("can_end_early"):
        return None
    mean, end = float(check["visited_mean"]), float(check["end_value"])
    if mean >= end:
        return None
    what = f"the absorbing state's {end:.4g}" if check.get("absorbing") else "ending it (0)"
    return (f"warning: this {reward.method} reward pays more for ending an episode early than for "
            f"going on: over the {check['visited_states']} states the sessions visited a step pays "
            f"{mean:.4g} on average (max {float(check['visited_max']):.4g}, "
            f"{100 * float(check['share_below_end']):.0f}% of them below {what}), though the "
            "taught episode went on: RL under it learns to end episodes early")
