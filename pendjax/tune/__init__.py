"""Gradient-based tuning of controller parameters over batches of initial states."""

from .config import ConfigError, TuneConfig, load_config
from .engine import CheckpointError, Problem, TuneResult, build_problem, evaluate, tune
from .families import FAMILIES, EnergyFamily, LQRFamily, PolePlacementFamily, SlidingModeFamily
from .objectives import Objective, aggregate

__all__ = [
    "TuneConfig", "load_config", "ConfigError", "tune", "TuneResult", "Problem", "build_problem", "evaluate",
    "CheckpointError", "Objective", "aggregate", "FAMILIES", "PolePlacementFamily", "LQRFamily",
    "SlidingModeFamily", "EnergyFamily",
]
