"""Bridge from a sweep's train payload to :func:`soaprl.rl.training.run_training`."""

from __future__ import annotations

from typing import Any

from soaprl.errors import SoaprlError


def train_config(payload: dict[str, Any], files: dict[str, Any]):  # noqa: ANN201
    """The :class:`TrainConfig` of a payload, with the reward and reused policy loaded."""
    from soaprl.objectives.reward import LinearReward
    from soaprl.rl.training import TrainConfig
    from soaprl.store.sessions import read_session

    reward_body = None
    if payload["reward"] != "baseline":
        # The reward's body only: the file header's package version must not change run keys.
        reward_body = LinearReward.load(files["reward"], task=payload["task"]).to_dict()
    init_theta = None
    if payload["reuse"]:
        session = read_session(files["policy_session"])
        if session.policy_theta is None:
            raise SoaprlError(f"{files['policy_session']}: no finished episode to reuse")
        init_theta = tuple(float(v) for v in session.policy_theta.reshape(-1))
    return TrainConfig(
        scenario=payload["scenario"],
        reward=reward_body,
        reward_name=payload["reward"],
        init_theta=init_theta,
        method=payload["method"],
        episodes=payload["episodes"],
        eval_every=payload["eval_every"],
        seed=int(payload["seed"][0]),
        task=payload["task"],
    )


def train_one(payload: dict[str, Any], files: dict[str, Any]) -> dict[str, Any]:
    """Run one RL run; JSON-ready curves."""
    from soaprl.rl.training import run_training

    result = run_training(train_config(payload, files), int(payload["seed"][1]))
    return {
        "steps": result.steps.tolist(),
        "returns": result.returns.tolist(),
        "eval_episodes": result.eval_episodes.tolist(),
        "eval_steps": result.eval_steps.tolist(),
        "restarts": int(result.restarts),
        "seconds": float(result.wall_time),
    }
