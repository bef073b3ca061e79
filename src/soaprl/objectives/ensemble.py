"""Bootstrap ensembles of a learned reward, for RL that trusts only what they agree on.

A reward learned from 9-15 preferences is one guess among many that rank those episodes about
as well. `add_ensemble` draws ``members`` more: the same learner on the session's comparisons
resampled with replacement (SOAP: its eq. 5 steps; Bradley-Terry: its pairs, each member
refitted). PoWER's ``consensus`` (`soaprl.rl.search.PowerConfig`) then admits an exploration
only where most members agree it is no worse than the start, the reward-ensemble remedy for
over-optimizing a learned reward (Coste et al. 2024, "Reward Model Ensembles Help Mitigate
Overoptimization"). Members are seeded from ``seed`` alone, so one seed gives one ensemble.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.limits import check_int
from soaprl.objectives.reward import LinearReward
from soaprl.trajectory import Session

#: Members `soaprl learn-reward --ensemble` draws when asked without a number.
DEFAULT_MEMBERS = 32
#: The most members a reward may carry (each is a row of weights in its JSON).
MAX_MEMBERS = 1000
#: The learners whose comparisons a bootstrap resamples (each has a ``bootstrap`` method).
RESAMPLABLE = ("soap", "bt")


def check_ensemble(method: str, members: Any) -> int:
    """``members`` for a ``method``'s ensemble, checked: a one-line SoaprlError for a count out of
    2..`MAX_MEMBERS` or a learner whose comparisons cannot be resampled."""
    members = check_int(members, "ensemble members", low=2, high=MAX_MEMBERS)
    if method not in RESAMPLABLE:
        raise SoaprlError(f"--ensemble: {method} learns from demonstrations, not comparisons "
                          f"that can be resampled; use {' or '.join(RESAMPLABLE)}")
    return members


def add_ensemble(learner: Any, reward: LinearReward, sessions: Sequence[Session], spec: RBFSpec,
                 members: int, seed: int = 0) -> LinearReward:
    """``reward`` with ``members`` bootstrap members (`LinearReward.ensemble`), recorded in its
    config; a one-line SoaprlError for a learner whose comparisons cannot be resampled."""
    members = check_ensemble(learner.name, members)
    draw = getattr(learner, "learner", learner).bootstrap
    rng = np.random.default_rng(np.random.SeedSequence(int(seed)))
    rows = np.asarray(draw(sessions, spec, reward, members, rng), dtype=np.float64)
    # replace() checks the members as the reward's own weights are checked.
    return replace(reward, ensemble=rows, config={**reward.config, "ensemble": {
        "members": members, "seed": int(seed),
        "resampled": "comparisons, with replacement (the bootstrap)"}})
