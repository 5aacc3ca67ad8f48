"""Differentiable pendulum plants: parameters as frozen pytrees, pure dynamics, and the plant protocol."""

from .base import NotAPytreeWarning, Plant, PlantInfo, describe, plant_dataclass
from .cartpole import THETA, THETA_DOT, X_DOT, CartPole, X
from .double_pendulum import THETA1, THETA1_DOT, THETA2, THETA2_DOT, DoublePendulumCart
from .furuta import ALPHA, ALPHA_DOT, ARM, ARM_DOT, FurutaPendulum
from .linear_plant import LinearPlant
from .presets import (
    FRAME_000,
    FRAME_002,
    FRAME_003,
    FRAME_004,
    PRESETS,
    DocumentFrame,
    cartpole_000,
    cartpole_002,
    cartpole_003,
    double_pendulum_cart,
    preset,
    qube_servo2,
    reaction_wheel_004,
)
from .reaction_wheel import THETA_P, THETA_P_DOT, THETA_R, THETA_R_DOT, ReactionWheel

__all__ = [
    "Plant",
    "PlantInfo",
    "describe",
    "plant_dataclass",
    "NotAPytreeWarning",
    "CartPole",
    "ReactionWheel",
    "DoublePendulumCart",
    "FurutaPendulum",
    "LinearPlant",
    "DocumentFrame",
    "PRESETS",
    "preset",
    "cartpole_000",
    "cartpole_002",
    "cartpole_003",
    "reaction_wheel_004",
    "double_pendulum_cart",
    "qube_servo2",
    "FRAME_000",
    "FRAME_002",
    "FRAME_003",
    "FRAME_004",
    "X",
    "THETA",
    "X_DOT",
    "THETA_DOT",
    "THETA_P",
    "THETA_R",
    "THETA_P_DOT",
    "THETA_R_DOT",
    "THETA1",
    "THETA2",
    "THETA1_DOT",
    "THETA2_DOT",
    "ARM",
    "ALPHA",
    "ARM_DOT",
    "ALPHA_DOT",
]
