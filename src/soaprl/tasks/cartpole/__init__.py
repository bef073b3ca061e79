"""The cart-pole task of the paper (section IV-A), registered as ``cartpole``.

Everything of the task lives in this package: the env (`env`) and its numba physics,
the LQR reference teacher, the 4x4x4x4 RBF features, the transfer scenarios, the compiled
rollout, the engineered reward, the keyboard view and the experiment configs. The core finds
it only through the ``soaprl.tasks`` entry point naming `make_task`.
"""

from __future__ import annotations

from pathlib import Path

from soaprl.task import Task


def make_task() -> Task:
    """The ``cartpole`` [`Task`][soaprl.task.Task]."""
    from soaprl.tasks.cartpole.baseline import REFERENCE
    from soaprl.tasks.cartpole.env import DEFAULT_MAX_STEPS, PAPER_INIT_STATES, ContinuousCartPoleEnv
    from soaprl.tasks.cartpole.features import cartpole_policy_features, cartpole_reward_features
    from soaprl.tasks.cartpole.rollout import make_cartpole_rollout
    from soaprl.tasks.cartpole.scenarios import SCENARIOS
    from soaprl.tasks.cartpole.teacher import make_cartpole_teacher
    from soaprl.tasks.cartpole.view import cartpole_outcome, cartpole_view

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
        scenarios=SCENARIOS,
        make_rollout=make_cartpole_rollout,
        reference_reward=REFERENCE,
        keyboard_view=cartpole_view,
        outcome_text=cartpole_outcome,
        configs=Path(__file__).parent / "configs",
        max_steps=DEFAULT_MAX_STEPS,
        train_batch=_train_batch,
        source="builtin:cartpole",
    )


def _train_batch(pairs):  # noqa: ANN001, ANN202
    # Imported on first use: the lanes compile (or load from numba's cache) only for RL.
    from soaprl.tasks.cartpole.batch import run_training_pairs

    return run_training_pairs(pairs)
