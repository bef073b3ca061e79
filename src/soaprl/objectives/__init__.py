"""Objective learning: the linear reward, SOAP, REIRL, REIRLp, the preference perceptron."""

from soaprl.objectives.reward import LinearReward

__all__ = ["LinearReward"]
