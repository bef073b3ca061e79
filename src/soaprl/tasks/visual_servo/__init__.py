"""The visual-servoing task of the paper (section IV-B), registered as ``visual-servo``.

A KUKA iiwa 14 R820 with an eye-in-hand camera tracks a target moving on a screen. Everything
of the task lives in this package: kinematics (:mod:`.iiwa`), env, renderer and keyboard
view, the IBVS reference teacher, features, scenarios, the compiled rollout, the engineered
reward (eq. 8) and the study of figs. 6-7 (:mod:`.experiment`). The core finds it only through
the ``soaprl.tasks`` entry point naming :func:`make_task`.
"""

from __future__ import annotations

from soaprl.task import Task


def make_task() -> Task:
    """The ``visual-servo`` :class:`~soaprl.task.Task`."""
    from soaprl.tasks.visual_servo.task import visual_servo_task

    return visual_servo_task()


def register_envs() -> None:
    """Register ``soaprl/VisualServo-v0`` with gymnasium (idempotent)."""
    import gymnasium as gym

    if "soaprl/VisualServo-v0" not in gym.registry:
        gym.register(id="soaprl/VisualServo-v0", entry_point="soaprl.tasks.visual_servo.env:VisualServoEnv")


register_envs()
