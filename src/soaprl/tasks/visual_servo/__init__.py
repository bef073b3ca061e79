"""The visual-servoing task of the paper (section IV-B), registered as ``visual-servo``.

A KUKA iiwa 14 R820 with an eye-in-hand camera tracks a target moving on a screen. Everything
of the task lives in this package: kinematics (`iiwa`), env, renderer and keyboard
view, the IBVS reference teacher, features, scenarios, the compiled rollout, the engineered
reward (eq. 8) and the study of figs. 6-7 (`experiment`). The core finds it only through
the ``soaprl.tasks`` entry point naming `make_task`.
"""

from __future__ import annotations

from pathlib import Path

from soaprl.task import Task


def make_task() -> Task:
    """The ``visual-servo`` [`Task`][soaprl.task.Task] (teaching on A1 + A4 at 30 Hz)."""
    from soaprl.tasks.visual_servo.baseline import REFERENCE
    from soaprl.tasks.visual_servo.env import DT, TEACH_JOINTS
    from soaprl.tasks.visual_servo.rollout import (
        VS_ROLL_OUT_START,
        VS_SEARCH_OPTIONS,
        make_visual_servo_rollout,
    )
    from soaprl.tasks.visual_servo.task import (
        SCENARIOS,
        TASK_NAME,
        TEACH_ENV_OPTIONS,
        episode_extras,
        make_visual_servo_env,
        solved,
        visual_servo_policy_features,
        visual_servo_reward_features,
    )
    from soaprl.tasks.visual_servo.teacher import make_visual_servo_teacher
    from soaprl.tasks.visual_servo.view import visual_servo_view

    return Task(
        name=TASK_NAME,
        dt=DT,
        action_dim=len(TEACH_JOINTS),
        policy_features=visual_servo_policy_features,
        reward_features=visual_servo_reward_features,
        make_env=make_visual_servo_env,
        make_teacher=make_visual_servo_teacher,
        solved=solved,
        default_env_options=dict(TEACH_ENV_OPTIONS),
        episode_extras=episode_extras,
        scenarios=SCENARIOS,
        make_rollout=make_visual_servo_rollout,
        reference_reward=REFERENCE,
        keyboard_view=visual_servo_view,
        report=_report,
        configs=Path(__file__).parent / "configs",
        search_defaults=VS_SEARCH_OPTIONS["p"],
        roll_out_start=VS_ROLL_OUT_START["p"],
        source="builtin:visual-servo",
    )


def _report(results, out, **options):  # noqa: ANN001, ANN003, ANN202
    from soaprl.tasks.visual_servo.experiment import write_study_report

    return write_study_report(results, out, **options)
