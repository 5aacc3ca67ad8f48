"""Tuning-run configuration: one frozen dataclass, checked before anything compiles."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Optional

__all__ = ["TuneConfig", "load_config", "ConfigError"]


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range (the message names the key)."""


_PLANTS = ("000", "002", "003", "004")
#: Families that need a cart-pole model (the energy supervisor and the sliding mode are cart-pole laws).
_CARTPOLE_ONLY = ("smc", "energy")
_FAMILIES = ("poles", "lqr", "smc", "energy")


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """Everything that defines a tuning run (and must match when it resumes).

    Attributes
    ----------
    plant : str
        Plant preset ("000", "002", "003", "004"; 004 takes the "poles" and "lqr" families).
    family : str
        "poles", "lqr", "smc" or "energy".
    init : dict
        Classical parameters the family starts from (e.g. ``{"poles": [-1, -1, -1, -1]}``;
        complex pole pairs as ``{"poles": [-3.9, -0.5], "pairs": [[-3.9, 8.65]]}``).
    reference : dict, optional
        Another classical design to compare with: ``{"family": ..., "init": {...}, "label": ...}``.
    x0_low, x0_high : list of float
        Initial states drawn uniformly in this box (length = number of states).
    horizon, dt : float
        Rollout length and step, s.
    u_max : float
        Actuator limit (N, or motor command for 003).
    batch, test_batch : int
        Initial states per step (resampled each step) and in the held-out test set.
    steps, lr, clip_norm : int, float, float
        Optimiser: adam with global-norm clipping, step size decaying from
        ``lr`` to ``0.05 lr`` along a cosine.
    eval_every, checkpoint_every : int
        Hard evaluation and checkpoint periods, in steps.
    seed, test_seed : int
        Keys of the training draws (folded with the step) and of the test set.
    objective : dict
        Keyword arguments of :class:`~pendjax.tune.Objective` (its
        ``angle_index`` defaults to the plant's pendulum angle).
    sharpness : float
        Sharpness of the smooth surrogates.
    success_angle_deg : float
        A held-out trajectory succeeds if |θ| stays below this over the last 0.5 s.
    plant_spreads : dict
        Robust tuning: relative spreads of plant fields (``{"m": 0.3}``); each
        training state, and each held-out state, comes with its own plant
        drawn uniformly in ``p (1 ± s)``, while the controller keeps its
        nominal model. Empty: the nominal plant only.
    nan_steps : list of int
        Fault injection for testing: the gradient at these steps is replaced by NaN.
    """

    plant: str = "000"
    family: str = "lqr"
    init: dict = dataclasses.field(default_factory=dict)
    reference: Optional[dict] = None
    x0_low: tuple = (0.0, -0.5235987755982988, 0.0, 0.0)
    x0_high: tuple = (0.0, 0.5235987755982988, 0.0, 0.0)
    horizon: float = 2.0
    dt: float = 1e-3
    u_max: float = 0.45
    batch: int = 128
    test_batch: int = 256
    steps: int = 150
    lr: float = 0.2
    clip_norm: float = 1.0
    eval_every: int = 25
    checkpoint_every: int = 25
    seed: int = 0
    test_seed: int = 1
    objective: dict = dataclasses.field(default_factory=dict)
    sharpness: float = 20.0
    success_angle_deg: float = 2.0
    plant_spreads: dict = dataclasses.field(default_factory=dict)
    nan_steps: tuple = ()

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, raw: dict) -> "TuneConfig":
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

    def validate(self) -> "TuneConfig":
        def need(cond, key, msg):
            if not cond:
                raise ConfigError(f"{key}: {msg}")

        need(self.plant in _PLANTS, "plant", f"unknown preset {self.plant!r}; known: {list(_PLANTS)}")
        need(self.family in _FAMILIES, "family", f"unknown family {self.family!r}; known: {list(_FAMILIES)}")
        need(not (self.plant == "004" and self.family in _CARTPOLE_ONLY), "family",
             f"{self.family!r} is a cart-pole law; plant 004 (reaction wheel) takes 'poles' or 'lqr'")
        n = 4
        need(len(self.x0_low) == n, "x0_low", f"needs {n} entries (one per state), got {len(self.x0_low)}")
        need(len(self.x0_high) == n, "x0_high", f"needs {n} entries (one per state), got {len(self.x0_high)}")
        need(all(lo <= hi for lo, hi in zip(self.x0_low, self.x0_high)), "x0_low",
             "empty initial-state distribution: every x0_low must be <= x0_high")
        for key in ("horizon", "dt", "u_max", "lr", "clip_norm", "sharpness", "success_angle_deg"):
            v = getattr(self, key)
            need(math.isfinite(v) and v > 0, key, f"must be a positive number, got {v}")
        need(self.dt < self.horizon, "dt", f"must be smaller than the horizon ({self.horizon} s)")
        for key in ("batch", "test_batch", "steps", "eval_every", "checkpoint_every"):
            need(getattr(self, key) >= 1, key, f"must be a positive integer, got {getattr(self, key)}")
        from ..plants import preset

        nominal = preset(self.plant)
        for k, v in self.plant_spreads.items():
            need(hasattr(nominal, k), "plant_spreads", f"plant {self.plant} has no field {k!r}")
            need(isinstance(v, (int, float)) and 0 <= v < 1, "plant_spreads", f"spread of {k!r} must be in [0, 1)")
        if self.reference is not None:
            need(isinstance(self.reference, dict) and self.reference.get("family") in _FAMILIES, "reference",
                 f"needs a 'family' in {list(_FAMILIES)}")
        from .objectives import Objective

        try:
            Objective(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in self.objective.items()})
        except TypeError as e:
            raise ConfigError(f"objective: {e}") from None
        except ValueError as e:
            raise ConfigError(str(e)) from None
        return self


def _coerce(name, value, default):
    """Accept TOML/CLI types that mean the default's type; reject the rest, naming the key."""
    if isinstance(default, bool):
        ok = isinstance(value, bool)
    elif isinstance(default, int) and not isinstance(default, bool):
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif isinstance(default, float):
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        value = tuple(value) if ok else value
    elif isinstance(default, dict) or default is None:
        ok = isinstance(value, dict) or value is None
    else:
        ok = True
    if not ok:
        raise ConfigError(f"{name}: expected {type(default).__name__ if default is not None else 'a table'}, "
                          f"got {value!r} ({type(value).__name__})")
    return value


def load_config(path) -> TuneConfig:
    """Read a TOML file into a checked :class:`TuneConfig`."""
    import tomllib

    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML ({e})") from None
    return TuneConfig.from_dict(raw)
