"""Differentiable pendulum plants: parameters as frozen pytrees, pure dynamics."""

from .base import Plant
from .cartpole import CartPole, THETA, THETA_DOT, X, X_DOT
from .reaction_wheel import ReactionWheel, THETA_P, THETA_P_DOT, THETA_R, THETA_R_DOT
from .presets import (
    FRAME_000, FRAME_002, FRAME_003, FRAME_004, PRESETS, DocumentFrame,
    cartpole_000, cartpole_002, cartpole_003, preset, reaction_wheel_004,
)

__all__ = [
    "Plant", "CartPole", "ReactionWheel", "DocumentFrame", "PRESETS", "preset",
    "cartpole_000", "cartpole_002", "cartpole_003", "reaction_wheel_004",
    "FRAME_000", "FRAME_002", "FRAME_003", "FRAME_004",
    "X", "THETA", "X_DOT", "THETA_DOT", "THETA_P", "THETA_R", "THETA_P_DOT", "THETA_R_DOT",
]
