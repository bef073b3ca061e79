"""``import soaprl`` registers every built-in gymnasium id, whichever is imported first, cheaply."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from soaprl.tasks import GYM_ENVS

# Makes, resets and steps every soaprl id; prints what it saw as one JSON line.
MAKE_ALL = """
import json, sys
{imports}
import numpy as np
ids = sorted(i for i in gym.registry if i.startswith("soaprl/"))
shapes = {{}}
for env_id in ids:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape))
    assert env.observation_space.contains(obs), env_id
    shapes[env_id] = list(np.shape(obs))
    env.close()
print(json.dumps(shapes))
"""


def _fresh(code: str) -> str:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "SDL_VIDEODRIVER": "dummy"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


@pytest.mark.parametrize("imports",
                         ["import gymnasium as gym, soaprl", "import soaprl\nimport gymnasium as gym"],
                         ids=["gymnasium-first", "soaprl-first"])
def test_every_builtin_id_is_made_after_a_bare_import(imports):
    shapes = json.loads(_fresh(MAKE_ALL.format(imports=imports)))
    assert sorted(shapes) == sorted(GYM_ENVS)
    assert all(len(s) == 1 and s[0] > 0 for s in shapes.values())


def test_import_soaprl_imports_neither_gymnasium_nor_task_code():
    loaded = json.loads(_fresh(
        "import json, sys, soaprl\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith(('gymnasium', 'soaprl.tasks')))))"))
    assert loaded == []


def test_the_entry_points_name_the_envs_gym_makes():
    import gymnasium as gym

    for env_id, entry_point in GYM_ENVS.items():
        assert gym.spec(env_id).entry_point == entry_point
        module, name = entry_point.split(":")
        assert module.startswith("soaprl.tasks.") and name.endswith("Env")
