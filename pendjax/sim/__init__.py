"""Closed-loop simulation: integrators, rollouts with lax.scan, disturbances, batching."""

from .disturbances import Disturbance, Impulse, NoDisturbance, Pulse, Step, SumOf
from .integrators import euler_step, rk4_step
from .rollout import Trajectory, n_steps_for, simulate, simulate_batch

__all__ = [
    "Trajectory", "simulate", "simulate_batch", "n_steps_for", "rk4_step", "euler_step",
    "Disturbance", "NoDisturbance", "Step", "Pulse", "Impulse", "SumOf",
]
