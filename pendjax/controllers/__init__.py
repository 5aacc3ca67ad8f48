"""Control laws as pure, differentiable pytrees."""

from .base import Controller, Sampled
from .state_feedback import StateFeedback

__all__ = ["Controller", "Sampled", "StateFeedback"]
