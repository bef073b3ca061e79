"""Upper bounds on sizes a user can ask for, checked before anything is allocated.

A typo such as ``counts = [200, 200, 200, 200]`` or ``max_steps = 10**12`` would otherwise
ask numpy for terabytes (a MemoryError deep inside, or a swap storm) or teach forever. Each
limit is far above what the paper's studies use; docs/troubleshooting.md lists them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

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


#: How deeply arrays and tables (TOML) or arrays and objects (JSON) may sit in one another in
#: a file soaprl reads. Its own files nest a few levels; Python's parsers recurse per level and
#: a few hundred levels end them with a RecursionError.
MAX_NESTING = 64


def nesting_depth(value: object) -> int:
    """How deeply lists and dicts sit in one another in ``value`` (a scalar: 0), iteratively."""
    deepest = 0
    stack = [(value, 1)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children = item.values()
        elif isinstance(item, list | tuple):
            children = item
        else:
            continue
        deepest = max(deepest, depth)
        if depth > MAX_NESTING:
            break  # deep enough to refuse: no need to walk the rest
        stack.extend((child, depth + 1) for child in children if isinstance(child, dict | list | tuple))
    return deepest


def _too_deep(where: str) -> SoaprlError:
    prefix = f"{where}: " if where else ""
    return SoaprlError(f"{prefix}arrays or tables nest more than {MAX_NESTING} levels deep; soaprl "
                       f"reads at most {MAX_NESTING}")


def load_toml(text: str, where: str = "") -> dict:
    """``tomllib.loads`` with the nesting limit: too deep is one line naming ``where``.

    The parser's own errors (``tomllib.TOMLDecodeError``) pass through for the caller's message.
    """
    import tomllib

    return _parsed(tomllib.loads, text, where)


def load_json(text: str | bytes, where: str = "") -> object:
    """``json.loads`` with the nesting limit (``json.JSONDecodeError`` passes through)."""
    import json

    return _parsed(json.loads, text, where)


def _parsed(parse: Callable[[Any], Any], text: str | bytes, where: str) -> Any:
    """``parse(text)``, refused in one line when it nests deeper than `MAX_NESTING`."""
    try:
        doc = parse(text)
    except RecursionError:
        raise _too_deep(where) from None
    if nesting_depth(doc) > MAX_NESTING:
        raise _too_deep(where)
    return doc
