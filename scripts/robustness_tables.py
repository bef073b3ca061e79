"""Recompute a robustness study's table from its committed per-session rows.

    python scripts/robustness_tables.py docs/results/robustness/mountain-car.json \
        docs/results/robustness/mountain-car-rows.csv.gz

Prints the Markdown table `soaprl.experiments.robustness.table` makes, from the shares
recomputed from the rows file (one RL result a line: condition, teacher seed, reward row, what
kind of reward the learner gave (``learned``, ``zero``, ``end-only``), absorbing, start, the
verdict): sessions whose reward is zero or pays only the absorbing end get rows of their own.

    python scripts/robustness_tables.py --overview mistake-5,mistake-10,mistake-20 \
        cartpole=docs/results/robustness/cartpole.json,docs/results/robustness/cartpole-rows.csv.gz ...

Prints the table over several tasks (`soaprl.experiments.robustness.overview`), each task's
shares recomputed from its rows file; the conditions named after ``--overview`` make the last
column (the reuse start under them, over every task).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """Print the recomputed table."""
    from soaprl.errors import SoaprlError
    from soaprl.experiments.robustness import overview, recompute

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--overview", metavar="CONDITIONS", default=None,
                    help="print the table over several tasks; args are TASK=SUMMARY,ROWS")
    ap.add_argument("files", nargs="+", help="SUMMARY ROWS, or with --overview TASK=SUMMARY,ROWS ...")
    args = ap.parse_args(argv)
    try:
        if args.overview is not None:
            studies = {}
            for spec in args.files:
                task, _, paths = spec.partition("=")
                summary, _, rows = paths.partition(",")
                if not (task and summary and rows):
                    raise ValueError(f"{spec!r}: expected TASK=SUMMARY,ROWS")
                studies[task] = recompute(Path(summary), Path(rows))[0]
            text = overview(studies, noisy=[c for c in args.overview.split(",") if c])
        elif len(args.files) != 2:
            raise ValueError("expected SUMMARY ROWS")
        else:
            _, text = recompute(Path(args.files[0]), Path(args.files[1]))
    except (OSError, ValueError, KeyError, SoaprlError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
