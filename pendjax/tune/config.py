"""Tuning-run configuration (TOML, CLI): a thin adapter that builds a :class:`~pendjax.tune.Problem`.

A config names presets (``plant = "000"``, ``family = "lqr"``) or a user's
factories as ``"package.module:function"``: the plant factory is called with
``plant_args`` as keyword arguments, the family factory with the plant and
``family_args``. Everything is checked before anything compiles, and every
error names the key.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import numbers
import os
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .optimizers import default_optimizer
from .problem import Problem

if TYPE_CHECKING:
    import optax

__all__ = ["TuneConfig", "RunSettings", "load_config", "ConfigError", "resolve_factory", "DEFAULT_TUNE"]


class RunSettings(NamedTuple):
    """The loop's settings of a tuning run (the defaults of :func:`~pendjax.tune.tune` and of a config)."""

    steps: int = 150
    eval_every: int = 25
    checkpoint_every: int = 25


# A config holds no copy of another object's defaults: each is read from where it is defined.
_PROBLEM: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(Problem)}
_OPTIMIZER = {k: v.default for k, v in inspect.signature(default_optimizer).parameters.items()}
_RUN = RunSettings()

#: The main job, ``pendjax tune`` without a config: the 000 cart-rod, θ0 uniform in ±30°, 0.45 N hard limit;
#: LQR weights tuned from Q = I, R = 1, compared with the document's best fixed poles (-10).
DEFAULT_TUNE = {
    "plant": "000",
    "family": "lqr",
    "init": {"Q_diag": [1.0, 1.0, 1.0, 1.0], "R_diag": [1.0]},
    "reference": {
        "family": "poles",
        "init": {"poles": [-10.0, -10.002, -10.004, -10.006]},
        "label": "document poles at -10",
    },
}


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range (the message names the key)."""


def resolve_factory(spec: str, key: str) -> Callable[..., Any]:
    """The callable named by ``"package.module:function"`` (``key`` names the config entry in errors)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ConfigError(f"{key}: {spec!r} is neither a preset nor a factory 'package.module:function'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ConfigError(f"{key}: cannot import {module_name!r} for {spec!r} ({e})") from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"{key}: {module_name!r} has no {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"{key}: {spec!r} is not callable")
    return obj


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Everything that defines a tuning run from a file (and must match when it resumes).

    Attributes
    ----------
    plant : str
        A plant preset (``pendjax.plants.PRESETS``: "000", "002", "003",
        "004", "double_pendulum", "qube") or a factory ``"package.module:function"``.
    plant_args : dict
        Keyword arguments of the plant factory.
    family : str
        "poles", "lqr", "smc", "energy", or a factory ``"package.module:function"``
        called as ``factory(plant, **family_args)`` that returns a family.
    family_args : dict
        Keyword arguments of the family (for the presets: added to the
        limit and smoothing that ``u_max``, ``saturation`` and ``sharpness``
        make, e.g. ``{"k_x": 1.0}`` for "energy").
    init : dict
        Classical parameters the family starts from, ``family.init(**init)``
        (e.g. ``{"poles": [-1, -1, -1, -1]}``; complex pole pairs as
        ``{"poles": [-3.9, -0.5], "pairs": [[-3.9, 8.65]]}``).
    reference : dict, optional
        Another classical design of a preset family to compare with:
        ``{"family": ..., "init": {...}, "label": ...}``.
    x0_low, x0_high : list of float
        Initial states drawn uniformly in this box (one entry per state; the
        default is the 000 study's ±30° for four-state plants).
    horizon, dt : float
        Rollout length and step, s.
    u_max : float
        Actuator limit (N, or motor command for 003).
    batch, test_batch : int
        Initial states per step (resampled each step) and in the held-out test set.
    steps, lr, clip_norm : int, float, float
        Optimiser: adam with global-norm clipping, step size decaying from
        ``lr`` to ``0.05 lr`` along a cosine (:func:`~pendjax.tune.default_optimizer`).
    eval_every, checkpoint_every : int
        Hard evaluation and checkpoint periods, in steps.
    seed, test_seed : int
        Keys of the training draws (folded with the step) and of the test set.
    objective : dict
        Keyword arguments of :class:`~pendjax.tune.Objective`.
    sharpness : float
        Sharpness of the smooth surrogates.
    saturation : str
        The smooth actuator limit tuning descends on: a name of
        :data:`pendjax.actuators.SATURATIONS` (default ``"softplus"``;
        ``"polynomial"`` is the cheapest); validation always uses the hard
        clip. Parsed once, into the preset family's ``limit`` object.
    success_angle_deg : float
        A held-out trajectory succeeds if every pendulum angle stays within
        this of upright (and slower than 0.5 rad/s) over the last 0.5 s.
    plant_spreads : dict
        Robust tuning: relative spreads of plant fields (``{"m": 0.3}``); each
        training state, and each held-out state, comes with its own plant
        drawn uniformly in ``p (1 ± s)``, while the controller keeps its
        nominal model. Empty: the nominal plant only.
    """

    plant: str = "000"
    plant_args: dict = dataclasses.field(default_factory=dict)
    family: str = "lqr"
    family_args: dict = dataclasses.field(default_factory=dict)
    init: dict = dataclasses.field(default_factory=dict)
    reference: dict | None = None
    x0_low: tuple = (0.0, -0.5235987755982988, 0.0, 0.0)
    x0_high: tuple = (0.0, 0.5235987755982988, 0.0, 0.0)
    horizon: float = _PROBLEM["horizon"]
    dt: float = _PROBLEM["dt"]
    u_max: float = 0.45
    batch: int = _PROBLEM["batch"]
    test_batch: int = _PROBLEM["test_batch"]
    steps: int = _RUN.steps
    lr: float = _OPTIMIZER["lr"]
    clip_norm: float = _OPTIMIZER["clip_norm"]
    eval_every: int = _RUN.eval_every
    checkpoint_every: int = _RUN.checkpoint_every
    seed: int = _PROBLEM["seed"]
    test_seed: int = _PROBLEM["test_seed"]
    objective: dict = dataclasses.field(default_factory=dict)
    sharpness: float = 20.0
    saturation: str = "softplus"
    success_angle_deg: float = 2.0
    plant_spreads: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, raw: dict) -> TuneConfig:
        """Build and check a config; unknown keys, wrong types and bad values raise :class:`ConfigError`."""
        if not isinstance(raw, dict):
            raise ConfigError(f"config must be a table of keys, got {type(raw).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - set(fields))
        if unknown:
            raise ConfigError(f"unknown config key(s) {unknown}; known: {sorted(fields)}")
        values = {}
        for name, value in raw.items():
            default = getattr(cls(), name)
            values[name] = _coerce(name, value, default)
        config = cls(**values)
        config.validate()
        return config

    # ------------------------------------------------------------ building

    def make_plant(self) -> Any:
        """The nominal plant: a preset, or the factory called with ``plant_args``."""
        from ..plants import PRESETS, describe

        if self.plant in PRESETS:
            if self.plant_args:
                raise ConfigError(f"plant_args: preset {self.plant!r} takes no arguments")
            plant = PRESETS[self.plant]()
        else:
            factory = resolve_factory(self.plant, "plant")
            try:
                plant = factory(**self.plant_args)
            except (TypeError, ValueError) as e:
                raise ConfigError(f"plant: {self.plant}(**plant_args) failed: {e}") from None
        try:
            describe(plant)
        except ValueError as e:
            raise ConfigError(f"plant: {e}") from None
        return plant

    def make_family(self, plant: Any, name: str, init: dict) -> Any:
        """A family by preset name or factory, for ``plant``."""
        from .families import FAMILIES, as_family

        if name in FAMILIES:
            from ..actuators import Smooth, saturation

            cls = FAMILIES[name]
            kw: dict[str, Any] = dict(model=plant, limit=saturation(self.saturation, self.u_max, self.sharpness))
            if "smoothing" in {f.name for f in dataclasses.fields(cls)}:
                kw["smoothing"] = Smooth(self.sharpness)
            if name == "poles":
                kw["n_pairs"] = len(init.get("pairs", ()))
            kw.update(self.family_args if name == self.family else {})
            try:
                return cls(**kw)
            except (TypeError, ValueError) as e:
                raise ConfigError(f"family: {name!r} on plant {self.plant!r}: {e}") from None
        factory = resolve_factory(name, "family")
        try:
            return as_family(factory(plant, **self.family_args))
        except (TypeError, ValueError) as e:
            raise ConfigError(f"family: {name}(plant, **family_args) failed: {e}") from None

    def problem(self) -> Problem:
        """The :class:`~pendjax.tune.Problem` this config describes (checked; nothing compiles)."""
        from ..metrics import Upright
        from .objectives import Objective
        from .problem import Box, Candidate

        self.validate()
        plant = self.make_plant()
        family = self.make_family(plant, self.family, self.init)
        start = _init(family, self.init, "init")
        baselines = {}
        if self.reference:
            ref_init = self.reference.get("init", {})
            ref = self.make_family(plant, self.reference["family"], ref_init)
            baselines[self.reference.get("label", "reference")] = Candidate.from_family(
                ref, _init(ref, ref_init, "reference.init")
            )
        try:
            objective_kw: dict[str, Any] = {
                k: (tuple(v) if isinstance(v, list) else v) for k, v in self.objective.items()
            }
            objective = Objective(**objective_kw)
            return Problem(
                plant=plant,
                family=family,
                initial_states=Box(self.x0_low, self.x0_high),
                objective=objective,
                plants=dict(self.plant_spreads) or None,
                start=start,
                horizon=self.horizon,
                dt=self.dt,
                batch=self.batch,
                test_batch=self.test_batch,
                seed=self.seed,
                test_seed=self.test_seed,
                success=Upright(float(np.deg2rad(self.success_angle_deg)), 0.5, 0.5),
                baselines=baselines,
                input_limit=self.u_max,
                name=f"{self.family} on plant {self.plant}",
            )
        except TypeError as e:
            raise ConfigError(f"objective: {e}") from None
        except ValueError as e:
            raise ConfigError(str(e)) from None

    def optimizer(self) -> optax.GradientTransformationExtraArgs:
        """The configured optax transformation (:func:`~pendjax.tune.default_optimizer`)."""
        return default_optimizer(self.steps, self.lr, self.clip_norm)

    def run_settings(self) -> RunSettings:
        """The loop's settings: steps, evaluation and checkpoint periods."""
        return RunSettings(self.steps, self.eval_every, self.checkpoint_every)

    def split(self) -> tuple[Problem, optax.GradientTransformationExtraArgs, RunSettings]:
        """``(problem, optimizer, run settings)``: what :func:`~pendjax.tune.tune` takes, built once.

        ``tune(problem, optimizer, **settings._asdict())`` runs what
        ``tune(config)`` runs, except that the result does not carry the
        config, and a checkpoint of one cannot be resumed by the other (the
        config is part of a run's identity).
        """
        return self.problem(), self.optimizer(), self.run_settings()

    # ------------------------------------------------------------ checking

    def validate(self) -> TuneConfig:
        def need(cond, key, msg):
            if not cond:
                raise ConfigError(f"{key}: {msg}")

        from ..plants import PRESETS
        from .families import FAMILIES

        for key, value in (("plant", self.plant), ("family", self.family)):
            known = PRESETS if key == "plant" else FAMILIES
            need(
                value in known or ":" in value,
                key,
                f"unknown {key} {value!r}; known: {sorted(known)}, or a factory 'package.module:function'",
            )
        plant = self.make_plant()
        from ..plants import describe

        info = describe(plant)
        if self.family in ("smc", "energy"):
            need(
                info.state_dim == 4 and info.angle_indices == (1,) and hasattr(plant, "pendulum_energy"),
                "family",
                f"{self.family!r} is a cart-pole law; plant {self.plant} ({info.name}) takes 'poles' or 'lqr'",
            )
        n = info.state_dim
        need(
            len(self.x0_low) == n, "x0_low", f"needs {n} entries (one per state of {info.name}), got {len(self.x0_low)}"
        )
        need(
            len(self.x0_high) == n,
            "x0_high",
            f"needs {n} entries (one per state of {info.name}), got {len(self.x0_high)}",
        )
        for key in ("x0_low", "x0_high"):
            need(
                all(math.isfinite(v) for v in getattr(self, key)),
                key,
                f"must be finite, got {list(getattr(self, key))}",
            )
        need(
            all(lo <= hi for lo, hi in zip(self.x0_low, self.x0_high)),
            "x0_low",
            "empty initial-state distribution: every x0_low must be <= x0_high",
        )
        for key in ("horizon", "dt", "u_max", "lr", "clip_norm", "sharpness", "success_angle_deg"):
            v = getattr(self, key)
            need(math.isfinite(v) and v > 0, key, f"must be a positive number, got {v}")
        need(self.dt < self.horizon, "dt", f"must be smaller than the horizon ({self.horizon} s)")
        from ..actuators import SATURATIONS

        need(
            self.saturation in SATURATIONS,
            "saturation",
            f"must be one of {tuple(SATURATIONS)} (the smooth actuator limit of tuning), got {self.saturation!r}",
        )
        need(
            "saturation_kind" not in self.family_args,
            "family_args",
            f"saturation_kind is now the config's own key: saturation = {self.family_args.get('saturation_kind')!r}",
        )
        for key in ("batch", "test_batch", "steps", "eval_every", "checkpoint_every"):
            need(getattr(self, key) >= 1, key, f"must be a positive integer, got {getattr(self, key)}")
        for k, v in self.plant_spreads.items():
            need(hasattr(plant, k), "plant_spreads", f"plant {self.plant} has no field {k!r}")
            need(
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < 1,
                "plant_spreads",
                f"spread of {k!r} must be in [0, 1)",
            )
        if self.reference is not None:
            need(
                isinstance(self.reference, dict) and self.reference.get("family") in FAMILIES,
                "reference",
                f"needs a 'family' in {sorted(FAMILIES)}",
            )
        from .objectives import Objective

        try:
            objective_kw: dict[str, Any] = {
                k: (tuple(v) if isinstance(v, list) else v) for k, v in self.objective.items()
            }
            Objective(**objective_kw).bind(plant)
        except TypeError as e:
            raise ConfigError(f"objective: {e}") from None
        except ValueError as e:
            raise ConfigError(str(e)) from None
        return self


def _init(family, init: dict, key: str):
    if not callable(getattr(family, "init", None)):
        raise ConfigError(f"{key}: the family has no init(); a config can only start from family.init(**init)")
    try:
        return family.init(**init)
    except (TypeError, ValueError, NotImplementedError) as e:
        raise ConfigError(f"{key}: {e}") from None


def _coerce(name, value, default):
    """Accept TOML/CLI types that mean the default's type; reject the rest, naming the key."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int) and not isinstance(default, bool):
        ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
        value = int(value) if ok else value
    elif isinstance(default, float):
        ok = isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(
            isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)) for v in value
        )
        value = tuple(float(v) for v in value) if ok else value
    elif isinstance(default, dict) or default is None:
        ok = isinstance(value, dict) or value is None
    else:
        ok = True
    if not ok:
        raise ConfigError(
            f"{name}: expected {type(default).__name__ if default is not None else 'a table'}, "
            f"got {value!r} ({type(value).__name__})"
        )
    return value


def load_config(path: str | os.PathLike) -> TuneConfig:
    """Read a TOML file into a checked :class:`TuneConfig`."""
    import tomllib

    from ..storage import read_text

    text = read_text(path, "TOML config file", ConfigError)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{Path(path)}: not valid TOML ({e})") from None
    return TuneConfig.from_dict(raw)
