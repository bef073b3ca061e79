"""The tasks a teacher can teach, by name: env, features, reference teacher, success test.

A task bundles what the teaching loop, the reward learners and the RL engine need to know
about an environment, so that commands take a task name and nothing task-specific.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from soaprl.errors import SoaprlError
from soaprl.features import RBFSpec
from soaprl.teachers.base import Teacher, TeacherNoise
from soaprl.trajectory import Episode


@dataclass(frozen=True)
class Task:
    """What is needed to teach, learn a reward for, and train on one task."""

    name: str
    """Name used on the command line and in artifacts."""
    dt: float
    """Seconds per step (rescales the teacher's reaction delay)."""
    action_dim: int
    """Action dimensions (one correction per dimension)."""
    policy_features: Callable[[], RBFSpec]
    """Features f(s) of the policy and the human-feedback model."""
    reward_features: Callable[[], RBFSpec]
    """Features phi(s) of the learned reward."""
    make_env: Callable[..., gym.Env]
    """Build the env; keyword options are task-specific (init_state, masses, joints...)."""
    make_teacher: Callable[[TeacherNoise, np.random.Generator, gym.Env], Teacher]
    """The simulated reference teacher for an env of this task."""
    solved: Callable[[Episode], bool]
    """True when an episode shows the task done (the simulated teacher's green light)."""
    default_env_options: dict[str, Any]
    """Options of the teaching env used when none are given."""
    episode_extras: Callable[[Episode], dict[str, float]] | None = None
    """Task scalars recorded with each taught episode (e.g. mean tracking error)."""
    transfer_env_options: dict[str, Any] | None = None
    """Options of the transfer env where the taught policy cannot be reused, if any."""


def _cartpole() -> Task:
    from soaprl.envs.cartpole import DEFAULT_MAX_STEPS, PAPER_INIT_STATES, ContinuousCartPoleEnv
    from soaprl.features import cartpole_policy_features, cartpole_reward_features
    from soaprl.teachers.cartpole import make_cartpole_teacher

    return Task(
        name="cartpole",
        dt=0.02,
        action_dim=1,
        policy_features=cartpole_policy_features,
        reward_features=cartpole_reward_features,
        make_env=ContinuousCartPoleEnv,
        make_teacher=make_cartpole_teacher,
        solved=lambda ep: ep.length >= DEFAULT_MAX_STEPS and not ep.terminated,
        default_env_options={"init_state": PAPER_INIT_STATES[0]},
    )


def _visual_servo() -> Task:
    from soaprl.envs.visual_servo_task import visual_servo_task

    return visual_servo_task()


_FACTORIES: dict[str, Callable[[], Task]] = {"cartpole": _cartpole, "visual-servo": _visual_servo}


def task_names() -> tuple[str, ...]:
    """Names of the known tasks."""
    return tuple(_FACTORIES)


def get_task(name: str) -> Task:
    """The task called ``name``, or a one-line error listing the known ones."""
    if name not in _FACTORIES:
        raise SoaprlError(f"unknown task {name!r}; choose from {', '.join(_FACTORIES)}")
    return _FACTORIES[name]()
