"""Differentiable pendulum plants: parameters as frozen pytrees, pure dynamics, and the plant protocol."""

from .base import Plant, PlantInfo, describe
from .cartpole import CartPole, THETA, THETA_DOT, X, X_DOT
from .double_pendulum import DoublePendulumCart, THETA1, THETA1_DOT, THETA2, THETA2_DOT
from .linear_plant import LinearPlant
from .reaction_wheel import ReactionWheel, THETA_P, THETA_P_DOT, THETA_R, THETA_R_DOT
from .presets import (
    FRAME_000, FRAME_002, FRAME_003, FRAME_004, PRESETS, DocumentFrame,
    cartpole_000, cartpole_002, cartpole_003, double_pendulum_cart, preset, reaction_wheel_004,
)

__all__ = [
    "Plant", "PlantInfo", "describe", "CartPole", "ReactionWheel", "DoublePendulumCart", "LinearPlant",
    "DocumentFrame",
    "PRESETS", "preset", "cartpole_000", "cartpole_002", "cartpole_003", "reaction_wheel_004",
    "double_pendulum_cart", "FRAME_000", "FRAME_002", "FRAME_003", "FRAME_004",
    "X", "THETA", "X_DOT", "THETA_DOT", "THETA_P", "THETA_R", "THETA_P_DOT", "THETA_R_DOT",
    "THETA1", "THETA2", "THETA1_DOT", "THETA2_DOT",
]
