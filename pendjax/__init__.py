"""pendjax: a JAX workbench for differentiable tuning of pendulum controllers.

Importing pendjax does not change JAX's global configuration; enable float64
yourself (``jax.config.update("jax_enable_x64", True)``) where you need it,
as the CLI, the studies and the tests do.
"""

from ._pytree import stack, unstack
from . import actuators, controllers, linear, plants, sim
from .actuators import Saturation
from .controllers import Controller, Sampled, StateFeedback
from .linear import c2d, controllability, ctrb, linearize, observability, obsv
from .plants import CartPole, ReactionWheel, preset
from .sim import Impulse, Pulse, Step, Trajectory, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "__version__", "stack", "unstack", "actuators", "controllers", "linear", "plants", "sim",
    "Saturation", "Controller", "Sampled", "StateFeedback",
    "linearize", "ctrb", "obsv", "controllability", "observability", "c2d",
    "CartPole", "ReactionWheel", "preset",
    "Trajectory", "simulate", "simulate_batch", "Step", "Pulse", "Impulse",
]
