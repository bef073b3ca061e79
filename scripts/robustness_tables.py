"""Recompute a robustness study's table from its committed per-session rows.

    python scripts/robustness_tables.py docs/results/robustness/mountain-car.json \
        docs/results/robustness/mountain-car-rows.csv.gz

Prints the Markdown table `soaprl.experiments.robustness.table` makes, from the shares
recomputed from the rows file (one RL result a line: condition, teacher seed, reward row, what
kind of reward the learner gave (``learned``, ``zero``, ``end-only``), absorbing, start, the
verdict): sessions whose reward is zero or pays only the absorbing end get rows of their own.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Print the recomputed table."""
    from soaprl.errors import SoaprlError
    from soaprl.experiments.robustness import recompute

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("summary", type=Path)
    ap.add_argument("rows", type=Path)
    args = ap.parse_args(argv)
    try:
        _, text = recompute(args.summary, args.rows)
    except (OSError, ValueError, KeyError, SoaprlError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
