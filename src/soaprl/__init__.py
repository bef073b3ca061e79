"""soaprl: teach a robot with corrective feedback (COACH) and learn its objective (SOAP).

The public API, in the order of the method::

    import soaprl

    taught = soaprl.teach("cartpole", teacher="noisy", seed=0, session="run1.db")
    reward = soaprl.learn_reward(["run1.db"], method="reirl")     # or taught.reward (SOAP)
    result = soaprl.train("cartpole", reward=reward, scenario="heavy-pole", runs=5, episodes=300)

Functions: [`teach`][soaprl.api.teach], [`learn_reward`][soaprl.api.learn_reward],
[`train`][soaprl.api.train], [`read_session`][soaprl.store.sessions.read_session]; tasks:
[`Task`][soaprl.task.Task], [`Scenario`][soaprl.task.Scenario], [`register_task`][soaprl.task.register_task],
[`get_task`][soaprl.task.get_task],
[`task_names`][soaprl.task.task_names], [`gym_task`][soaprl.gym_task.gym_task]; artifacts:
[`LinearReward`][soaprl.objectives.reward.LinearReward], [`LinearPolicy`][soaprl.policy.LinearPolicy],
[`Session`][soaprl.trajectory.Session], [`Episode`][soaprl.trajectory.Episode],
[`TeachResult`][soaprl.teaching.TeachResult], [`TrainResult`][soaprl.api.TrainResult],
[`RunResult`][soaprl.rl.training.RunResult]; RL libraries: the gymnasium wrapper
[`LearnedReward`][soaprl.wrappers.LearnedReward] and its stable-baselines3 VecEnv twin
[`LearnedRewardVecEnv`][soaprl.vec_wrappers.LearnedRewardVecEnv]; errors:
[`SoaprlError`][soaprl.errors.SoaprlError]. Everything else is internal and may change between minor versions.

Names are imported on first use, so ``import soaprl`` (and every ``soaprl`` command) stays
fast; [`LearnedRewardVecEnv`][soaprl.vec_wrappers.LearnedRewardVecEnv] needs the ``sb3`` extra.

``import soaprl`` registers the built-in gymnasium ids (``soaprl/ContinuousCartPole-v0``,
``soaprl/VisualServo-v0``) by name, without importing any task code: at once when gymnasium
is already imported, else the moment it is (importing gymnasium here would make this import
ten times slower).
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING, Any

from soaprl._version import __version__
from soaprl.rl.simd_target import apply_cached as _apply_simd_target

_apply_simd_target()  # before numba loads: the lanes' target measured on this CPU (rl/simd_target.py)

if TYPE_CHECKING:
    from soaprl.api import TrainResult, learn_reward, teach, train
    from soaprl.errors import SoaprlError
    from soaprl.gym_task import gym_task
    from soaprl.objectives.reward import LinearReward
    from soaprl.policy import LinearPolicy
    from soaprl.rl.training import RunResult
    from soaprl.store.sessions import read_session
    from soaprl.task import Scenario, Task, get_task, register_task, task_names
    from soaprl.teaching import TeachResult
    from soaprl.trajectory import Episode, Session
    from soaprl.vec_wrappers import LearnedRewardVecEnv
    from soaprl.wrappers import LearnedReward

#: Public name -> the module that defines it.
_LOCATIONS = {
    "teach": "soaprl.api",
    "learn_reward": "soaprl.api",
    "train": "soaprl.api",
    "TrainResult": "soaprl.api",
    "read_session": "soaprl.store.sessions",
    "Task": "soaprl.task",
    "Scenario": "soaprl.task",
    "register_task": "soaprl.task",
    "get_task": "soaprl.task",
    "task_names": "soaprl.task",
    "gym_task": "soaprl.gym_task",
    "LinearReward": "soaprl.objectives.reward",
    "LinearPolicy": "soaprl.policy",
    "Session": "soaprl.trajectory",
    "Episode": "soaprl.trajectory",
    "TeachResult": "soaprl.teaching",
    "RunResult": "soaprl.rl.training",
    "LearnedReward": "soaprl.wrappers",
    "LearnedRewardVecEnv": "soaprl.vec_wrappers",
    "SoaprlError": "soaprl.errors",
}

# A literal list (not built from _LOCATIONS) so linters and type checkers read it.
__all__ = [
    "Episode", "LearnedReward", "LearnedRewardVecEnv", "LinearPolicy", "LinearReward",
    "RunResult", "Scenario", "Session", "SoaprlError", "Task", "TeachResult", "TrainResult",
    "__version__", "get_task", "gym_task", "learn_reward", "read_session", "register_task",
    "task_names", "teach", "train",
]


class _RegisterOnGymnasiumImport:
    """A one-shot import hook: once gymnasium's own module has run, register our env ids."""

    def find_spec(self, name: str, path: Any = None, target: Any = None) -> Any:
        """Hand back gymnasium's own spec, with a loader that registers after executing it."""
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        import importlib.util

        spec = importlib.util.find_spec(name)  # the real finders' answer (this hook is gone)
        loader = getattr(spec, "loader", None)
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        run = loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            _register_gym_envs()

        loader.exec_module = exec_module
        return spec


def _register_gym_envs() -> None:
    # The built-in tasks' table of ids: strings only, no task code (test_architecture).
    from soaprl.tasks import register_envs

    register_envs()


if "gymnasium" in sys.modules:
    _register_gym_envs()
elif not any(isinstance(f, _RegisterOnGymnasiumImport) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterOnGymnasiumImport())


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    module = _LOCATIONS.get(name)
    if module is None:
        raise AttributeError(f"module 'soaprl' has no attribute {name!r}")
    try:
        value = getattr(importlib.import_module(module), name)
    except ImportError as exc:
        if name == "LearnedRewardVecEnv":
            raise ImportError("soaprl.LearnedRewardVecEnv needs stable-baselines3: "
                              "install soaprl[sb3]") from exc
        raise
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    """The public names (what ``help(soaprl)`` and tab completion list)."""
    return sorted({*globals(), *__all__})
