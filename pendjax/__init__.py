"""pendjax: a JAX workbench for differentiable tuning of pendulum controllers.

Importing pendjax does not change JAX's global configuration; enable float64
yourself (``jax.config.update("jax_enable_x64", True)``) where you need it,
as the CLI, the studies and the tests do.

Every module and subpackage is an attribute after ``import pendjax as pj``
(``pj.design.lqr``, ``pj.tune.Problem``, ``pj.robust``, ``pj.plots``...);
the ones the core does not need are imported on first use (PEP 562), so
``import pendjax`` stays quick.
"""

from . import actuators, controllers, fastmath, linear, plants, signals, sim
from ._pytree import combine, filter_jit, partition, stack, unstack
from .actuators import Clip, Hard, PolynomialClip, Saturation, Smooth, SoftplusClip, harden
from .compilation_cache import enable_compilation_cache
from .compiles import CompileLog, count_compiles
from .controllers import Controller, Policy, Sampled, StateFeedback
from .linear import c2d, controllability, ctrb, from_statespace, linearize, observability, obsv, to_statespace
from .plants import CartPole, DoublePendulumCart, FurutaPendulum, LinearPlant, ReactionWheel, plant_dataclass, preset
from .signals import Impulse, Pulse, SmoothStep, Step
from .sim import RK4, Euler, Trajectory, simulate, simulate_batch

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "stack",
    "unstack",
    "partition",
    "combine",
    "filter_jit",
    "actuators",
    "controllers",
    "fastmath",
    "linear",
    "plants",
    "signals",
    "sim",
    "enable_compilation_cache",
    "count_compiles",
    "CompileLog",
    "Saturation",
    "Clip",
    "SoftplusClip",
    "PolynomialClip",
    "Hard",
    "Smooth",
    "harden",
    "Controller",
    "Policy",
    "Sampled",
    "StateFeedback",
    "linearize",
    "ctrb",
    "obsv",
    "controllability",
    "observability",
    "c2d",
    "to_statespace",
    "from_statespace",
    "CartPole",
    "ReactionWheel",
    "DoublePendulumCart",
    "FurutaPendulum",
    "LinearPlant",
    "preset",
    "plant_dataclass",
    "Trajectory",
    "simulate",
    "simulate_batch",
    "RK4",
    "Euler",
    "Step",
    "SmoothStep",
    "Pulse",
    "Impulse",
]

#: Modules imported on first attribute access: the layers above the simulator, and the tools beside it.
#: (``studies`` is the ``studies/`` folder, installed as ``pendjax.studies``.)
_LAZY = frozenset(
    {"design", "metrics", "animation", "tune", "robust", "storage", "plots", "distributed", "cli", "studies"}
)


def __getattr__(name):
    if name in _LAZY:
        import importlib

        # import_module also binds the module as an attribute here, so this runs once per name.
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _LAZY)
