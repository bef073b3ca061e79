"""Per-claim verdicts of several reproductions side by side, per measure.

    python scripts/claims_table.py LABEL=SUMMARY.json [LABEL=SUMMARY.json ...]

e.g. ``0.1.0=<(git show v010:docs/results/cartpole/summary.json) 0.2.0=... new=OUT/summary.json``.
Prints a markdown table: figure, claim, then per summary its verdicts as executed / evaluated
(reports of soaprl 0.1.0 checked the executed rollouts only: "-" for evaluated). A summary
that checked every claim under every measure (``measures`` per claim) gets one column per
measure, the one the claim's words point to in brackets. Claims are matched by figure and
text; a claim a summary does not have shows "-".
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

MARK = {True: "holds", False: "fails", None: "-"}


def _claims(path: Path) -> dict[tuple[str, str], dict]:
    summary = json.loads(path.read_text())
    return {(str(f["figure"]), c["text"]): c for f in summary["figures"] for c in f["claims"]}


def _measures(claims: dict[tuple[str, str], dict]) -> list[str]:
    for c in claims.values():
        if "measures" in c:
            return list(c["measures"])
    return []


def _pair(ex: bool | None, ev: bool | None) -> str:
    return f"{MARK[ex]} / {MARK[ev]}"


def main(argv: list[str] | None = None) -> int:
    """Print the table."""
    args = sys.argv[1:] if argv is None else argv
    if not args or any("=" not in a for a in args):
        print("error: give LABEL=SUMMARY.json arguments", file=sys.stderr)
        return 2
    columns = []
    try:
        for a in args:
            label, path = a.split("=", 1)
            columns.append((label, _claims(Path(path))))
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: cannot read a summary ({exc})", file=sys.stderr)
        return 2
    head, keys = ["figure", "claim"], set()
    for label, claims in columns:
        keys |= set(claims)
        ms = _measures(claims)
        head += [f"{label}: {m}" for m in ms] if ms else [label]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for key in sorted(keys):
        cells = [key[0], key[1]]
        for _, claims in columns:
            c = claims.get(key, {})
            ms = _measures(claims)
            if not ms:
                cells.append(_pair(c.get("reproduced"), c.get("reproduced_evaluated")))
                continue
            for m in ms:
                v = (c.get("measures") or {}).get(m)
                cell = "-" if v is None else _pair(v["executed"]["reproduced"], v["evaluated"]["reproduced"])
                cells.append(f"[{cell}]" if c.get("measure") == m else cell)
        print("| " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
