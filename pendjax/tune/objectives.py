"""Tuning objectives: per-trajectory costs with smooth surrogates, and batch aggregations."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import metrics

__all__ = ["Objective", "aggregate"]

_KINDS = ("itae", "ise", "iae", "swing_up_time")
_AGGREGATES = ("mean", "cvar", "softmax")


@dataclasses.dataclass(frozen=True)
class Objective:
    r"""What a tuning minimises, per trajectory, then over the batch.

    ``kind``:

    * ``"ise" | "iae" | "itae"``: of the weighted state error
      ``e = sqrt(Σ w_i x_i²)`` (``state_weights``; |e| is smoothed as
      ``sqrt(e² + δ²)`` in smooth mode);
    * ``"swing_up_time"``: time spent outside the capture cone
      ``∫ [cos θ < cos θ_up] dt`` (smooth: a sigmoid of the margin).

    Plus ``effort_weight ∫ u² dt`` and ``tv_weight Σ|Δu|`` (smoothed). The
    batch is aggregated by the mean, ``CVaR_α`` (mean of the worst 1-α
    fraction) or a soft maximum ``τ log mean exp(J/τ)`` (``temperature τ``).
    """

    kind: str = "itae"
    state_weights: tuple = (1.0, 1.0, 0.0, 0.0)
    effort_weight: float = 0.0
    tv_weight: float = 0.0
    aggregate: str = "mean"
    alpha: float = 0.9
    temperature: float = 1.0
    angle_index: int = 1
    upright_angle: float = 0.35
    delta: float = 1e-3

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"objective.kind must be one of {_KINDS}, got {self.kind!r}")
        if self.aggregate not in _AGGREGATES:
            raise ValueError(f"objective.aggregate must be one of {_AGGREGATES}, got {self.aggregate!r}")
        if not 0.0 <= self.alpha < 1.0:
            raise ValueError(f"objective.alpha must be in [0, 1), got {self.alpha}")

    def per_trajectory(self, traj, smooth: bool):
        """Cost of each trajectory, shape (B,)."""
        ts, xs, us = traj.ts, traj.xs, traj.us
        if self.kind == "swing_up_time":
            margin = jnp.cos(xs[..., self.angle_index]) - jnp.cos(self.upright_angle)
            away = jax.nn.sigmoid(-50.0 * margin) if smooth else (margin <= 0).astype(xs.dtype)
            cost = metrics._trapezoid(away, ts)
        else:
            w = jnp.asarray(self.state_weights, dtype=xs.dtype)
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

    def __call__(self, traj, smooth: bool):
        return aggregate(self.per_trajectory(traj, smooth), self.aggregate, self.alpha, self.temperature)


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
