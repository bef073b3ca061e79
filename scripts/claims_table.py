"""Per-claim verdicts of two reproductions side by side: before (one curve) and after (both).

    python scripts/claims_table.py OLD/summary.json NEW/summary.json

Prints a markdown table: figure, claim, the old verdict (executed rollouts only, as reports
of soaprl 0.1.0 checked), and the new verdicts on the executed and the evaluated curves.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _claims(path: Path) -> dict[tuple[str, str], dict]:
    summary = json.loads(path.read_text())
    return {(f["figure"], c["text"]): c for f in summary["figures"] for c in f["claims"]}


def main() -> None:
    """Print the table."""
    old, new = (_claims(Path(p)) for p in sys.argv[1:3])
    mark = {True: "holds", False: "fails", None: "-"}
    print("| figure | claim | before (executed) | after, executed | after, evaluated |")
    print("|---|---|---|---|---|")
    for key in sorted(set(old) | set(new)):
        o, n = old.get(key, {}), new.get(key, {})
        print(f"| {key[0]} | {key[1]} | {mark[o.get('reproduced')]} | {mark[n.get('reproduced')]} | "
              f"{mark[n.get('reproduced_evaluated')]} |")


if __name__ == "__main__":
    main()
