"""Tuning objectives: per-trajectory costs with smooth surrogates, and batch aggregations.

An objective is anything with ``per_trajectory(traj, smooth) -> (B,)`` and
``aggregate(costs) -> scalar``; a plain function ``(traj, smooth) -> (B,)``
becomes one with :func:`as_objective`. :class:`Objective` is pendjax's own:
ISE/IAE/ITAE of a weighted state norm, swing-up time, effort, input variation.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp

from .. import fastmath, metrics

__all__ = ["Objective", "FunctionObjective", "as_objective", "aggregate"]

_KINDS = ("itae", "ise", "iae", "swing_up_time")
_AGGREGATES = ("mean", "cvar", "softmax")


def _check_aggregate(how, alpha, name="objective"):
    if how not in _AGGREGATES:
        raise ValueError(f"{name}.aggregate must be one of {_AGGREGATES}, got {how!r}")
    if not 0.0 <= alpha < 1.0:
        raise ValueError(f"{name}.alpha must be in [0, 1), got {alpha}")


@dataclasses.dataclass(frozen=True)
class Objective:
    r"""What a tuning minimises, per trajectory, then over the batch.

    ``kind``:

    * ``"ise" | "iae" | "itae"``: of the weighted state error
      ``e = sqrt(Σ w_i x_i²)`` (``state_weights``, one per state; default:
      1 on every position, 0 on every velocity; |e| is smoothed as
      ``sqrt(e² + δ²)`` in smooth mode);
    * ``"swing_up_time"``: time spent outside the capture cone
      ``∫ [cos θ < cos θ_up] dt`` of the angle ``angle_index`` (default: the
      plant's first angle; smooth: a sigmoid of the margin).

    Plus ``effort_weight ∫ u² dt`` and ``tv_weight Σ|Δu|`` (smoothed). The
    batch is aggregated by the mean, ``CVaR_α`` (mean of the worst 1-α
    fraction) or a soft maximum ``τ log mean exp(J/τ)`` (``temperature τ``).
    The plant-dependent defaults are filled in by :meth:`bind`, which a
    :class:`~pendjax.tune.Problem` calls with its plant.
    """

    kind: str = "itae"
    state_weights: Optional[tuple] = None
    effort_weight: float = 0.0
    tv_weight: float = 0.0
    aggregate: str = "mean"
    alpha: float = 0.9
    temperature: float = 1.0
    angle_index: Optional[int] = None
    upright_angle: float = 0.35
    delta: float = 1e-3

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"objective.kind must be one of {_KINDS}, got {self.kind!r}")
        _check_aggregate(self.aggregate, self.alpha)
        if self.state_weights is not None:
            object.__setattr__(self, "state_weights", tuple(float(w) for w in self.state_weights))

    def bind(self, plant) -> "Objective":
        """A copy with the defaults that depend on the plant filled in (weights on the positions, the first angle)."""
        from ..plants.base import describe

        info = describe(plant)
        weights = self.state_weights
        if weights is None:
            weights = tuple(1.0 if i < info.state_dim // 2 else 0.0 for i in range(info.state_dim))
        elif len(weights) != info.state_dim:
            raise ValueError(f"objective.state_weights: need {info.state_dim} weights (one per state of "
                             f"{info.name}), got {len(weights)}")
        angle = self.angle_index
        if angle is None and self.kind == "swing_up_time":
            if not info.angle_indices:
                raise ValueError(f"objective: swing_up_time needs an angle; {info.name} declares none, "
                                 "give angle_index")
            angle = info.angle_indices[0]
        return dataclasses.replace(self, state_weights=weights, angle_index=angle)

    def per_trajectory(self, traj, smooth: bool):
        """Cost of each trajectory, shape (B,)."""
        ts, xs, us = traj.ts, traj.xs, traj.us
        if self.kind == "swing_up_time":
            if self.angle_index is None:
                raise ValueError("objective: call bind(plant) first (or give angle_index)")
            margin = jnp.cos(xs[..., self.angle_index]) - jnp.cos(self.upright_angle)
            away = fastmath.sigmoid(-50.0 * margin) if smooth else (margin <= 0).astype(xs.dtype)
            cost = metrics._trapezoid(away, ts)
        else:
            n = xs.shape[-1]
            weights = self.state_weights or tuple(1.0 if i < n // 2 else 0.0 for i in range(n))
            w = jnp.asarray(weights, dtype=xs.dtype)
            e2 = jnp.sum(w * xs**2, axis=-1)
            e = jnp.sqrt(e2 + self.delta**2) - self.delta if smooth else jnp.sqrt(e2)
            cost = {"ise": lambda: metrics.ise(ts, jnp.sqrt(e2)), "iae": lambda: metrics.iae(ts, e),
                    "itae": lambda: metrics.itae(ts, e)}[self.kind]()
        if self.effort_weight:
            dt = ts[..., 1] - ts[..., 0]
            cost = cost + self.effort_weight * jnp.sum(us**2, axis=(-2, -1)) * dt
        if self.tv_weight:
            du = jnp.diff(us, axis=-2)
            tv = jnp.sum(jnp.sqrt(du**2 + self.delta**2) - self.delta, axis=(-2, -1)) if smooth else \
                metrics.total_variation(us)
            cost = cost + self.tv_weight * tv
        return cost

    def reduce(self, costs):
        """The batch aggregate of per-trajectory costs."""
        return aggregate(costs, self.aggregate, self.alpha, self.temperature)

    def __call__(self, traj, smooth: bool):
        return self.reduce(self.per_trajectory(traj, smooth))

    @property
    def label(self) -> str:
        return self.kind.upper() if self.kind != "swing_up_time" else "time outside the capture cone"


@dataclasses.dataclass(frozen=True)
class FunctionObjective:
    """A user's per-trajectory cost ``fn(traj, smooth) -> (B,)`` with one of the batch aggregations."""

    fn: Callable
    aggregate: str = "mean"
    alpha: float = 0.9
    temperature: float = 1.0
    label: str = "objective"

    def __post_init__(self):
        _check_aggregate(self.aggregate, self.alpha, "FunctionObjective")

    def per_trajectory(self, traj, smooth: bool):
        return self.fn(traj, smooth)

    def reduce(self, costs):
        return aggregate(costs, self.aggregate, self.alpha, self.temperature)

    def __call__(self, traj, smooth: bool):
        return self.reduce(self.per_trajectory(traj, smooth))


def as_objective(obj: Any, plant=None):
    """An objective object for ``obj``: ours bound to ``plant``, a function wrapped, a protocol object as it is."""
    if obj is None:
        obj = Objective()
    if hasattr(obj, "bind") and plant is not None:
        return obj.bind(plant)
    if callable(getattr(obj, "per_trajectory", None)):
        if not callable(getattr(obj, "reduce", None)):
            raise ValueError(f"objective ({type(obj).__name__}) has per_trajectory but no reduce(costs)")
        return obj
    if callable(obj):
        return FunctionObjective(obj)
    raise ValueError(f"objective must be an Objective, a function (traj, smooth) -> per-trajectory costs, or an "
                     f"object with per_trajectory and reduce; got {type(obj).__name__}")


def aggregate(costs, how: str = "mean", alpha: float = 0.9, temperature: float = 1.0):
    """Mean, CVaR_α (mean of the worst ``ceil((1-α) B)`` costs) or soft maximum of a batch of costs."""
    if how == "mean":
        return jnp.mean(costs)
    if how == "cvar":
        k = max(1, int(round((1.0 - alpha) * costs.shape[0])))
        return jnp.mean(jax.lax.top_k(costs, k)[0])
    if how == "softmax":
        return temperature * (jax.nn.logsumexp(costs / temperature) - jnp.log(costs.shape[0]))
    raise ValueError(f"aggregate must be one of {_AGGREGATES}, got {how!r}")
