"""The built-in tasks, one package each; every one registers through the ``soaprl.tasks`` entry points.

The core never imports the task packages: it finds them through the same seam a user's task
uses ([`soaprl.register_task`][soaprl.task.register_task] or an entry point in ``pyproject.toml``). This file
names only the gymnasium ids of their envs, as strings, so ``import soaprl`` can register them
without importing any task code.
"""

from __future__ import annotations

#: Every built-in gymnasium env id -> its ``module:class`` entry point (imported by ``gym.make``).
GYM_ENVS = {
    "soaprl/ContinuousCartPole-v0": "soaprl.tasks.cartpole.env:ContinuousCartPoleEnv",
    "soaprl/VisualServo-v0": "soaprl.tasks.visual_servo.env:VisualServoEnv",
}


def register_envs() -> None:
    """Register every `GYM_ENVS` id with gymnasium (idempotent; imports gymnasium)."""
    import gymnasium as gym

    for env_id, entry_point in GYM_ENVS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)
