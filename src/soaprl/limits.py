"""Upper bounds on sizes a user can ask for, checked before anything is allocated.

A typo such as ``counts = [200, 200, 200, 200]`` or ``max_steps = 10**12`` would otherwise
ask numpy for terabytes (a MemoryError deep inside, or a swap storm) or teach forever. Each
limit is far above what the paper's studies use; docs/troubleshooting.md lists them.
"""

from __future__ import annotations

from soaprl.errors import SoaprlError

#: RBF features of one grid: the product of its counts (a policy holds this many weights
#: per action dimension, every step evaluates them all).
MAX_FEATURES = 1_000_000
#: Steps of one episode (``max_steps`` of a task file, ``--env max_steps=``).
MAX_STEPS = 1_000_000
#: Episodes of one teaching session or one RL run.
MAX_EPISODES = 1_000_000
#: Independent runs of one ``train`` or one experiment config.
MAX_RUNS = 100_000


def check_int(value: object, what: str, *, low: int = 1, high: int) -> int:
    """``value`` as an int in ``low..high``, else a one-line error naming ``what``."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise SoaprlError(f"{what}: expected a whole number, got {type(value).__name__} {value!r}")
    if value < low:
        raise SoaprlError(f"{what}: must be at least {low}, got {value}")
    if value > high:
        raise SoaprlError(f"{what}: {value} is more than soaprl allows ({high:,}; see "
                          "docs/troubleshooting.md, size limits)")
    return value
