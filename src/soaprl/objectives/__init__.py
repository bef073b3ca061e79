"""Objective learning: the linear reward, SOAP, REIRL, REIRLp, the preference perceptron."""

from soaprl.objectives.learners import ObjectiveLearner, get_learner, learner_names
from soaprl.objectives.reward import LinearReward

__all__ = ["LinearReward", "ObjectiveLearner", "get_learner", "learner_names"]
