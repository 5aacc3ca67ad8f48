"""Tuning objectives: per-trajectory costs with smooth surrogates, and batch aggregations.

An objective is anything with ``per_trajectory(traj, smooth) -> (B,)`` and
``aggregate(costs) -> scalar``; a plain function ``(traj, smooth) -> (B,)``
becomes one with :func:`as_objective`. :class:`Objective` is pendjax's own:
ISE/IAE/ITAE of a weighted state norm, swing-up time, effort, input variation.
"""

from __future__ import annotations

import dataclasses
import numbers
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import fastmath, metrics

if TYPE_CHECKING:
    from ..sim.trajectory import Trajectory

__all__ = ["Objective", "FunctionObjective", "as_objective", "aggregate", "fall_indicator"]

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
      ``sqrt(e² + δ²)`` in smooth mode), with the plant's pendulum angles
      wrapped to ``[-π, π)`` and falls held (see below);
    * ``"swing_up_time"``: time spent outside the capture cone
      ``∫ [cos θ < cos θ_up] dt`` of the angle ``angle_index`` (default: the
      plant's first angle; smooth: a sigmoid of the margin).

    Plus ``effort_weight ∫ u² dt`` and ``tv_weight Σ|Δu|`` (smoothed). The
    batch is aggregated by the mean, ``CVaR_α`` (mean of the worst 1-α
    fraction) or a soft maximum ``τ log mean exp(J/τ)`` (``temperature τ``).
    The plant-dependent defaults are filled in by :meth:`bind`, which a
    :class:`~pendjax.tune.Problem` calls with its plant.

    **Falls cost a bounded penalty.** A trajectory that starts within
    ``fall_angle`` of upright (every angle of ``angles``, by default the
    plant's ``angle_indices``) and later leaves it has fallen: from then on
    its error is held at ``fall_weight`` times the value it had when it
    fell, instead of growing with the spinning pendulum or the cart running
    off. A fall from error ``e_f`` at ``t_f`` thus costs ``fall_weight e_f
    (T² - t_f²) / 2`` of ITAE: bounded, so a fallen trajectory's gradient
    does not dominate the batch, and (with the default weight 10) dearer
    than lowering the other trajectories' errors usually pays for, so
    descent does not trade successes for a lower mean. (Measured on the
    QUBE-Servo 2 at ±5 V from ±20°: with weight 1 the tuned weights lowered
    the ITAE by 2/3 but lost states the start held; with 10 they held every
    held-out state.) Formally, with
    ``F(t)`` the running maximum of the fall indicator (hard: ``|θ| >
    fall_angle``; smooth: a sigmoid of the margin, slope ``fall_sharpness``
    per rad), the error is ``(1 - F(t)) e(t) + w Σ_{s≤t} e(s) ΔF(s)`` (``w`` the
    ``fall_weight``): ``e`` before the fall, ``w e(t_f)`` after it (and exactly ``e`` for a trajectory
    that never falls). Trajectories that start outside the cone (swing-ups)
    are not held. ``fall_angle=None`` turns this off (the plain integral).

    The trade-off, measured: held falls keep a few falling states from
    steering a batch of good ones (the QUBE-Servo 2 case above), but when
    most of the batch falls they make a later fall nearly as good as a catch:
    tuning the 000 poles from -1 (84 % of the ±30° states fall) reaches 18 %
    success with them and 100 % with ``fall_angle=None``, whose unbounded
    integral keeps pulling the falling states. For a rescue from a start that
    mostly fails, use ``Objective(fall_angle=None)``.
    """

    kind: str = "itae"
    state_weights: tuple | None = None
    effort_weight: float = 0.0
    tv_weight: float = 0.0
    aggregate: str = "mean"
    alpha: float = 0.9
    temperature: float = 1.0
    angle_index: int | None = None
    upright_angle: float = 0.35
    delta: float = 1e-3
    fall_angle: float | None = float(np.pi / 2)
    fall_sharpness: float = 20.0
    fall_weight: float = 10.0
    angles: tuple | None = None

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ValueError(f"objective.kind must be one of {_KINDS}, got {self.kind!r}")
        _check_aggregate(self.aggregate, self.alpha)
        if self.state_weights is not None:
            object.__setattr__(self, "state_weights", tuple(float(w) for w in self.state_weights))
        if self.fall_angle is not None:
            if (
                isinstance(self.fall_angle, bool)
                or not isinstance(self.fall_angle, numbers.Real)
                or not 0 < float(self.fall_angle) < np.pi
            ):
                raise ValueError(
                    f"objective.fall_angle must be an angle in (0, π) rad (or None: falls not held), "
                    f"got {self.fall_angle!r}"
                )
            object.__setattr__(self, "fall_angle", float(self.fall_angle))
        if (
            isinstance(self.fall_sharpness, bool)
            or not isinstance(self.fall_sharpness, numbers.Real)
            or not self.fall_sharpness > 0
        ):
            raise ValueError(f"objective.fall_sharpness must be a positive number (1/rad), got {self.fall_sharpness!r}")
        if (
            isinstance(self.fall_weight, bool)
            or not isinstance(self.fall_weight, numbers.Real)
            or not self.fall_weight > 0
        ):
            raise ValueError(f"objective.fall_weight must be a positive number, got {self.fall_weight!r}")
        if self.angles is not None:
            object.__setattr__(self, "angles", tuple(int(i) for i in self.angles))

    def bind(self, plant: Any) -> Objective:
        """A copy with the defaults that depend on the plant filled in (weights on the positions, the first angle)."""
        from ..plants.base import describe

        info = describe(plant)
        weights = self.state_weights
        if weights is None:
            weights = tuple(1.0 if i < info.state_dim // 2 else 0.0 for i in range(info.state_dim))
        elif len(weights) != info.state_dim:
            raise ValueError(
                f"objective.state_weights: need {info.state_dim} weights (one per state of "
                f"{info.name}), got {len(weights)}"
            )
        angle = self.angle_index
        if angle is None and self.kind == "swing_up_time":
            if not info.angle_indices:
                raise ValueError(
                    f"objective: swing_up_time needs an angle; {info.name} declares none, give angle_index"
                )
            angle = info.angle_indices[0]
        angles = info.angle_indices if self.angles is None else self.angles
        if any(not 0 <= i < info.state_dim for i in angles):
            raise ValueError(f"objective.angles: {angles} are not all states of {info.name} ({info.state_dim} states)")
        return dataclasses.replace(self, state_weights=weights, angle_index=angle, angles=tuple(angles))

    def error(self, xs: jax.Array, smooth: bool) -> jax.Array:
        """The weighted error ``e`` of every sample, angles wrapped and falls held: shape ``xs.shape[:-1]``."""
        n = xs.shape[-1]
        weights = self.state_weights or tuple(1.0 if i < n // 2 else 0.0 for i in range(n))
        w = jnp.asarray(weights, dtype=xs.dtype)
        angles = self.angles or ()
        if angles:
            idx = jnp.asarray(angles)
            xs = xs.at[..., idx].set(metrics.wrap_angle(xs[..., idx]))
        e2 = jnp.sum(w * xs**2, axis=-1)
        e = jnp.sqrt(e2 + self.delta**2) - self.delta if smooth else jnp.sqrt(e2)
        if angles and self.fall_angle is not None:
            fallen = fall_indicator(
                xs[..., jnp.asarray(angles)], self.fall_angle, self.fall_sharpness if smooth else None
            )
            rise = jnp.diff(fallen, axis=-1, prepend=jnp.zeros_like(fallen[..., :1]))
            # Before the fall e itself; from the fall on fall_weight times e(t_f) (with a smooth F, e averaged over
            # the fall's onset).
            e = (1.0 - fallen) * e + self.fall_weight * jnp.cumsum(e * rise, axis=-1)
        return e

    def per_trajectory(self, traj: Trajectory, smooth: bool) -> jax.Array:
        """Cost of each trajectory, shape (B,)."""
        ts, xs, us = traj.ts, traj.xs, traj.us
        if self.kind == "swing_up_time":
            if self.angle_index is None:
                raise ValueError("objective: call bind(plant) first (or give angle_index)")
            margin = jnp.cos(xs[..., self.angle_index]) - jnp.cos(self.upright_angle)
            away = fastmath.sigmoid(-50.0 * margin) if smooth else (margin <= 0).astype(xs.dtype)
            cost = metrics._trapezoid(away, ts)
        else:
            e = self.error(xs, smooth)
            cost = {
                "ise": lambda: metrics.ise(ts, e),
                "iae": lambda: metrics.iae(ts, e),
                "itae": lambda: metrics.itae(ts, e),
            }[self.kind]()
        if self.effort_weight:
            dt = ts[..., 1] - ts[..., 0]
            cost = cost + self.effort_weight * jnp.sum(us**2, axis=(-2, -1)) * dt
        if self.tv_weight:
            du = jnp.diff(us, axis=-2)
            tv = (
                jnp.sum(jnp.sqrt(du**2 + self.delta**2) - self.delta, axis=(-2, -1))
                if smooth
                else metrics.total_variation(us)
            )
            cost = cost + self.tv_weight * tv
        return cost

    def reduce(self, costs: jax.Array) -> jax.Array:
        """The batch aggregate of per-trajectory costs."""
        return aggregate(costs, self.aggregate, self.alpha, self.temperature)

    def __call__(self, traj: Trajectory, smooth: bool) -> jax.Array:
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

    def __post_init__(self) -> None:
        _check_aggregate(self.aggregate, self.alpha, "FunctionObjective")

    def per_trajectory(self, traj: Trajectory, smooth: bool) -> jax.Array:
        return self.fn(traj, smooth)

    def reduce(self, costs: jax.Array) -> jax.Array:
        return aggregate(costs, self.aggregate, self.alpha, self.temperature)

    def __call__(self, traj: Trajectory, smooth: bool) -> jax.Array:
        return self.reduce(self.per_trajectory(traj, smooth))


def fall_indicator(angles: jax.Array, fall_angle: float, sharpness: float | None = None) -> jax.Array:
    """``F(t)`` (..., T+1): 1 from the moment a pendulum angle left ``±fall_angle`` (its running maximum), else 0.

    ``angles`` (..., T+1, k) are the wrapped pendulum angles. Hard
    (``sharpness=None``): ``any |θ_i| > fall_angle`` so far; smooth: the running
    maximum of ``sigmoid(sharpness (max_i |θ_i| - fall_angle))``. Trajectories
    that start outside the cone (swing-ups) have ``F = 0`` throughout.
    """
    magnitude = jnp.max(jnp.abs(angles), axis=-1)
    if sharpness is None:
        indicator = (magnitude > fall_angle).astype(angles.dtype)
    else:
        indicator = jax.nn.sigmoid(sharpness * (magnitude - fall_angle))
    starts_up = (magnitude[..., :1] <= fall_angle).astype(angles.dtype)
    return jax.lax.cummax(indicator, axis=indicator.ndim - 1) * starts_up


def as_objective(obj: Any, plant: Any = None) -> Any:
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
    raise ValueError(
        f"objective must be an Objective, a function (traj, smooth) -> per-trajectory costs, or an "
        f"object with per_trajectory and reduce; got {type(obj).__name__}"
    )


def aggregate(costs: jax.Array, how: str = "mean", alpha: float = 0.9, temperature: float = 1.0) -> jax.Array:
    """Mean, CVaR_α (mean of the worst ``ceil((1-α) B)`` costs) or soft maximum of a batch of costs."""
    if how == "mean":
        return jnp.mean(costs)
    if how == "cvar":
        k = max(1, int(round((1.0 - alpha) * costs.shape[0])))
        return jnp.mean(jax.lax.top_k(costs, k)[0])
    if how == "softmax":
        return temperature * (jax.nn.logsumexp(costs / temperature) - jnp.log(costs.shape[0]))
    raise ValueError(f"aggregate must be one of {_AGGREGATES}, got {how!r}")
