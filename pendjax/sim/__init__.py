"""Closed-loop simulation: integrators, rollouts with lax.scan, batching.

One concept per module: :mod:`~pendjax.sim.trajectory` (the result),
:mod:`~pendjax.sim.checks` (the Python boundary), :mod:`~pendjax.sim.rollout`
(the core scan and :func:`simulate`), :mod:`~pendjax.sim.integrators` (the
integrator objects :class:`RK4`, :class:`Euler`, and the protocol a user's
own follows), :mod:`~pendjax.sim.batch` (batch
semantics and :func:`simulate_batch`), :mod:`~pendjax.sim.layout` (the CPU
component layout and sharding over devices). Disturbances are signals,
from :mod:`pendjax.signals` (their one home).
"""

from ..validation import TrajectoryTooLarge
from .batch import simulate_batch
from .checks import StepSizeWarning
from .integrators import RK4, Euler, Integrator, as_integrator, euler_step, rk4_step
from .rollout import simulate
from .trajectory import Trajectory, n_steps_for

__all__ = [
    "Trajectory",
    "simulate",
    "simulate_batch",
    "n_steps_for",
    "RK4",
    "Euler",
    "Integrator",
    "as_integrator",
    "rk4_step",
    "euler_step",
    "StepSizeWarning",
    "TrajectoryTooLarge",
]
