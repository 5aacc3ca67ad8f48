"""Control laws as pure, differentiable pytrees, and the source documents' designs as presets."""

from . import presets
from ._model import BoundaryLayer, SignSwitching, SmoothSignSwitching, TanhLayer
from .base import Controller, Sampled, as_controller
from .cartpole_laws import FeedbackLinearization, SlidingMode
from .hybrid import AngleSwitch, EnergySupervisor
from .observer_feedback import ObserverFeedback
from .policy import Policy
from .predictive import PredictiveControl
from .reaction_wheel import UpDownSwitch, friction_compensation
from .state_feedback import StateFeedback
from .swing_up import BangBang, EnergySwingUp, SpeedGradient, force_for_acceleration

__all__ = [
    "Controller",
    "Sampled",
    "as_controller",
    "Policy",
    "StateFeedback",
    "SlidingMode",
    "FeedbackLinearization",
    "BoundaryLayer",
    "SignSwitching",
    "TanhLayer",
    "SmoothSignSwitching",
    "BangBang",
    "EnergySwingUp",
    "SpeedGradient",
    "force_for_acceleration",
    "AngleSwitch",
    "EnergySupervisor",
    "ObserverFeedback",
    "UpDownSwitch",
    "friction_compensation",
    "PredictiveControl",
    "presets",
]
