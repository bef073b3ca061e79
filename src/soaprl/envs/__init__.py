"""The tasks: gymnasium envs and the compiled kernels that step the same physics."""

import gymnasium as gym


def register_envs() -> None:
    """Register the soaprl envs with gymnasium (idempotent)."""
    if "soaprl/ContinuousCartPole-v0" not in gym.registry:
        gym.register(
            id="soaprl/ContinuousCartPole-v0",
            entry_point="soaprl.envs.cartpole:ContinuousCartPoleEnv",
        )
    if "soaprl/VisualServo-v0" not in gym.registry:
        gym.register(
            id="soaprl/VisualServo-v0",
            entry_point="soaprl.envs.visual_servo:VisualServoEnv",
        )
