"""Gradient-based tuning of controller parameters over batches of initial states (and plants).

Object-first: a :class:`Problem` is built from a plant, a family, an
objective, samplers and baselines (any objects that follow the protocols);
:func:`tune` runs any optax transformation on it with held-out hard
evaluation, checkpoints and exact resume. :class:`TuneConfig` (TOML, the
CLI) is a thin adapter that builds a Problem.
"""

from .config import DEFAULT_TUNE, ConfigError, RunSettings, TuneConfig, load_config, resolve_factory
from .diagnose import Diagnosis, diagnose
from .engine import CheckpointError, Schedule, StepInfo, TuneResult, step_gradient, tune, with_sharpness
from .estimators import (
    Aggregation,
    Analytic,
    AntitheticSmoothing,
    BatchLoss,
    ClippedMean,
    Median,
    RobustAggregate,
    TrimmedMean,
)
from .families import (
    FAMILIES,
    EnergyFamily,
    Family,
    FunctionFamily,
    LQRFamily,
    PolePlacementFamily,
    SlidingModeFamily,
    as_family,
    default_stabilizer,
)
from .objectives import FunctionObjective, Objective, aggregate, as_objective
from .optimizers import default_optimizer
from .problem import Box, Candidate, Problem, RelativeSpread, evaluate
from .search import SearchResult, perturb, search
from .step_control import StepControl
from .swing_up import BangBangPump, EnergyPump, LQRStabilizer, PoleStabilizer, SwingUpFamily, WheelSwingUpFamily

__all__ = [
    "Problem",
    "Box",
    "RelativeSpread",
    "Candidate",
    "evaluate",
    "search",
    "perturb",
    "SearchResult",
    "tune",
    "TuneResult",
    "StepInfo",
    "default_optimizer",
    "CheckpointError",
    "Schedule",
    "StepControl",
    "with_sharpness",
    "step_gradient",
    "diagnose",
    "Diagnosis",
    "Analytic",
    "RobustAggregate",
    "Aggregation",
    "TrimmedMean",
    "Median",
    "ClippedMean",
    "AntitheticSmoothing",
    "BatchLoss",
    "SwingUpFamily",
    "EnergyPump",
    "BangBangPump",
    "PoleStabilizer",
    "LQRStabilizer",
    "WheelSwingUpFamily",
    "TuneConfig",
    "load_config",
    "ConfigError",
    "RunSettings",
    "resolve_factory",
    "DEFAULT_TUNE",
    "Objective",
    "FunctionObjective",
    "as_objective",
    "aggregate",
    "Family",
    "FunctionFamily",
    "as_family",
    "FAMILIES",
    "PolePlacementFamily",
    "LQRFamily",
    "SlidingModeFamily",
    "EnergyFamily",
    "default_stabilizer",
]
