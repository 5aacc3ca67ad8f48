"""pendjax: a JAX workbench for differentiable tuning of pendulum controllers.

Importing pendjax does not change JAX's global configuration; enable float64
yourself (``jax.config.update("jax_enable_x64", True)``) where you need it,
as the CLI, the studies and the tests do.
"""

from ._pytree import combine, filter_jit, partition, stack, unstack
from . import actuators, controllers, fastmath, linear, plants, signals, sim
from .compilation_cache import enable_compilation_cache
from .actuators import Saturation
from .controllers import Controller, Policy, Sampled, StateFeedback
from .linear import c2d, controllability, ctrb, from_statespace, linearize, observability, obsv, to_statespace
from .plants import CartPole, DoublePendulumCart, LinearPlant, ReactionWheel, preset
from .signals import Impulse, Pulse, SmoothStep, Step
from .sim import Trajectory, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "__version__", "stack", "unstack", "partition", "combine", "filter_jit",
    "actuators", "controllers", "fastmath", "linear", "plants", "signals", "sim", "enable_compilation_cache",
    "Saturation", "Controller", "Policy", "Sampled", "StateFeedback",
    "linearize", "ctrb", "obsv", "controllability", "observability", "c2d", "to_statespace", "from_statespace",
    "CartPole", "ReactionWheel", "DoublePendulumCart", "LinearPlant", "preset",
    "Trajectory", "simulate", "simulate_batch", "Step", "SmoothStep", "Pulse", "Impulse",
]
