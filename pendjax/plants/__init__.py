"""Differentiable pendulum plants: parameters as frozen pytrees, pure dynamics, and the plant protocol."""

from .base import NotAPytreeWarning, Plant, PlantInfo, describe, plant_dataclass
from .cartpole import CartPole, THETA, THETA_DOT, X, X_DOT
from .double_pendulum import DoublePendulumCart, THETA1, THETA1_DOT, THETA2, THETA2_DOT
from .furuta import ALPHA, ALPHA_DOT, ARM, ARM_DOT, FurutaPendulum
from .linear_plant import LinearPlant
from .reaction_wheel import ReactionWheel, THETA_P, THETA_P_DOT, THETA_R, THETA_R_DOT
from .presets import (
    FRAME_000, FRAME_002, FRAME_003, FRAME_004, PRESETS, DocumentFrame,
    cartpole_000, cartpole_002, cartpole_003, double_pendulum_cart, preset, qube_servo2, reaction_wheel_004,
)

__all__ = [
    "Plant", "PlantInfo", "describe", "plant_dataclass", "NotAPytreeWarning",
    "CartPole", "ReactionWheel", "DoublePendulumCart", "FurutaPendulum", "LinearPlant",
    "DocumentFrame",
    "PRESETS", "preset", "cartpole_000", "cartpole_002", "cartpole_003", "reaction_wheel_004",
    "double_pendulum_cart", "qube_servo2", "FRAME_000", "FRAME_002", "FRAME_003", "FRAME_004",
    "X", "THETA", "X_DOT", "THETA_DOT", "THETA_P", "THETA_R", "THETA_P_DOT", "THETA_R_DOT",
    "THETA1", "THETA2", "THETA1_DOT", "THETA2_DOT", "ARM", "ALPHA", "ARM_DOT", "ALPHA_DOT",
]
