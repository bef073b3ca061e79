"""``soaprl.train(workers=2)`` from a script without a main guard: one clear error, no hang.

Workers are spawned and import the calling script again; without the guard each would call
``train`` once more (and, with ``out=``, claim the jobs and never run them). The guard script
must still work.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = '''
import sys
import soaprl
{guard}r = soaprl.train({task!r}, runs=2, episodes=2, eval_every=1, workers=2, out={out!r})
{guard}print("runs", len(r.runs))
'''


@pytest.mark.processes(3)
@pytest.mark.parametrize("guarded", [False, True])
def test_train_with_workers_from_a_script(tmp_path, guarded):
    task = str(REPO / "examples" / "pendulum" / "pendulum.toml")
    guard = "if __name__ == '__main__':\n    " if guarded else ""
    text = SCRIPT.format(guard="", task=task, out=str(tmp_path / "r.db"))
    if guarded:
        body = [line for line in text.splitlines() if line.startswith(("r =", "print"))]
        head = [line for line in text.splitlines() if not line.startswith(("r =", "print"))]
        text = "\n".join(head) + "\n" + guard + "\n    ".join(body) + "\n"
    script = tmp_path / "script.py"
    script.write_text(text)
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=240, cwd=tmp_path)
    if guarded:
        assert proc.returncode == 0 and "runs 2" in proc.stdout, proc.stderr
    else:
        assert proc.returncode == 1
        last = [ln for ln in proc.stderr.splitlines() if ln.startswith("soaprl.errors")][-1]
        assert "__main__" in last and "workers=1" in last
