"""scripts/claims_table.py: verdicts of several reproductions side by side, per measure."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "claims_table.py"


def _summary(path: Path, claims: list[dict]) -> Path:
    path.write_text(json.dumps({"figures": [{"figure": "3a", "claims": claims}]}))
    return path


def test_old_and_new_summaries_side_by_side(tmp_path) -> None:
    old = _summary(tmp_path / "old.json", [{"text": "reuse wins", "reproduced": False}])
    v = {"executed": {"reproduced": True}, "evaluated": {"reproduced": False}}
    no = {"executed": {"reproduced": False}, "evaluated": {"reproduced": False}}
    new = _summary(tmp_path / "new.json", [{"text": "reuse wins", "measure": "auc100", "reproduced": True,
                                            "reproduced_evaluated": False,
                                            "measures": {"final": no, "auc100": v}}])
    proc = subprocess.run([sys.executable, str(SCRIPT), f"0.1.0={old}", f"new={new}"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "| figure | claim | 0.1.0 | new: final | new: auc100 |"
    assert lines[2] == "| 3a | reuse wins | fails / - | fails / fails | [holds / fails] |"
    bad = subprocess.run([sys.executable, str(SCRIPT), str(old)], capture_output=True, text=True, check=False)
    assert bad.returncode == 2 and bad.stderr.startswith("error:")
