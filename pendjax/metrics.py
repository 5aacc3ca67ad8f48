"""Performance measures of trajectories (hard, for reporting).

All functions take time-major arrays and reduce over time; they broadcast
over leading batch axes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, overload

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

if TYPE_CHECKING:
    from .sim.trajectory import Trajectory

__all__ = [
    "ise",
    "iae",
    "itae",
    "total_variation",
    "settling_time",
    "upright_at_end",
    "wrap_angle",
    "angle_error",
    "Upright",
    "ANGLE_TOL",
]

#: The angle tolerance of "upright" that every layer shares (tuning, the robustness layer, the reports): 2°, in rad.
#: One number, so that a success rate means the same thing wherever it is printed.
ANGLE_TOL = math.radians(2.0)


@overload
def wrap_angle(theta: jax.Array) -> jax.Array: ...
@overload
def wrap_angle(theta: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angle(theta: float) -> float: ...
def wrap_angle(theta: jax.Array | np.ndarray | float) -> jax.Array | np.ndarray | float:
    """Angle wrapped to ``[-π, π)``: upright is 0 whichever way round the pendulum went."""
    return (theta + jnp.pi) % (2 * jnp.pi) - jnp.pi


def _trapezoid(y, ts):
    dt = jnp.diff(ts, axis=-1)
    return jnp.sum(0.5 * (y[..., 1:] + y[..., :-1]) * dt, axis=-1)


def ise(ts: ArrayLike, e: ArrayLike) -> jax.Array:
    """Integral of the squared error ``∫ e² dt`` (trapezoidal); ``e`` shape (..., T+1)."""
    return _trapezoid(e**2, ts)


def iae(ts: ArrayLike, e: ArrayLike) -> jax.Array:
    """Integral of the absolute error ``∫ |e| dt``."""
    return _trapezoid(jnp.abs(e), ts)


def itae(ts: ArrayLike, e: ArrayLike) -> jax.Array:
    """Integral of time times absolute error ``∫ t |e| dt``."""
    return _trapezoid(ts * jnp.abs(e), ts)


def total_variation(u: ArrayLike) -> jax.Array:
    """``Σ |u_{k+1} - u_k|`` over time, axis -2 of (..., T, m), summed over inputs: chattering."""
    return jnp.sum(jnp.abs(jnp.diff(u, axis=-2)), axis=(-2, -1))


def settling_time(ts: jax.Array | np.ndarray, e: jax.Array | np.ndarray, band: ArrayLike) -> jax.Array:
    """First time after which ``|e| ≤ band`` holds to the end; ``inf`` if it never settles.

    ``e`` (..., T+1). A trajectory already inside the band throughout settles at ``ts[0]``.
    """
    outside = jnp.abs(e) > band
    T1 = e.shape[-1]
    idx = jnp.arange(T1)
    last_outside = jnp.max(jnp.where(outside, idx, -1), axis=-1)
    settled_at = jnp.minimum(last_outside + 1, T1 - 1)
    t = jnp.take(ts, settled_at) if ts.ndim == 1 else jnp.take_along_axis(ts, settled_at[..., None], -1)[..., 0]
    return jnp.where(last_outside == T1 - 1, jnp.inf, t)


def upright_at_end(
    xs: jax.Array | np.ndarray,
    angle_index: int,
    velocity_index: int,
    angle_tol: ArrayLike = ANGLE_TOL,
    rate_tol: ArrayLike = 0.5,
    window: int = 100,
) -> jax.Array:
    """True where the pendulum stayed near upright over the last ``window`` samples.

    ``|wrap(θ)| < angle_tol`` rad and ``|θ̇| < rate_tol`` rad/s throughout the
    window, and the whole trajectory is finite.
    """
    theta = wrap_angle(xs[..., -window:, angle_index])
    rate = xs[..., -window:, velocity_index]
    finite = jnp.all(jnp.isfinite(xs), axis=(-2, -1))
    return finite & jnp.all(jnp.abs(theta) < angle_tol, axis=-1) & jnp.all(jnp.abs(rate) < rate_tol, axis=-1)


def angle_error(xs: jax.Array | np.ndarray, angles: Sequence[int] | ArrayLike) -> jax.Array:
    """``sqrt(Σ_i wrap(θ_i)²)`` over the angle indices ``angles``, shape ``xs.shape[:-1]``: |wrap(θ)| for one angle."""
    wrapped = wrap_angle(xs[..., jnp.asarray(angles)])
    return jnp.sqrt(jnp.sum(wrapped**2, axis=-1))


@dataclasses.dataclass(frozen=True)
class Upright:
    """Success, for any plant: every pendulum angle near upright and slow over the last ``window`` seconds.

    A trajectory succeeds when it is finite and, at each of the last
    ``window / Δ`` recorded samples (Δ the recording interval; at most half
    of the trajectory), each angle in ``angles`` is within
    ``angle_tol`` rad of upright (wrapped, so a full turn counts as upright)
    and its rate within ``rate_tol`` rad/s. By default the angles are the
    plant's ``angle_indices`` and the rates its ``rate_indices``
    (:func:`pendjax.plants.describe`): the pendulum of a cart-pole, both
    links of a double pendulum, the pendulum but not the wheel of 004.

    The defaults are the criterion of every layer (:func:`pendjax.tune.tune`,
    :mod:`pendjax.robust`, the reports): 2° (:data:`ANGLE_TOL`), 0.5 rad/s,
    over the last 0.5 s.

    Parameters
    ----------
    angle_tol : float
        rad.
    rate_tol : float
        rad/s.
    window : float
        s; independent of the integration step and of how often the
        trajectory was recorded.
    angles, rates : tuple of int, optional
        State indices, to judge other states than the plant declares.
    position_limit : float, optional
        Also require every position state that is not an angle (a cart's
        ``x``) to stay within ``±position_limit`` over the whole trajectory
        (a finite rail); m.
    """

    angle_tol: float = ANGLE_TOL
    rate_tol: float = 0.5
    window: float = 0.5
    angles: tuple | None = None
    rates: tuple | None = None
    position_limit: float | None = None

    def __post_init__(self) -> None:
        if self.position_limit is not None and not (
            isinstance(self.position_limit, (int, float))
            and math.isfinite(self.position_limit)
            and self.position_limit > 0
        ):
            raise ValueError(f"Upright.position_limit must be a positive number or None, got {self.position_limit!r}")
        for name in ("angle_tol", "rate_tol", "window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"Upright.{name} must be a positive number, got {v!r}")

    def indices(self, plant: Any = None) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """``(angles, rates)`` judged for ``plant``; a clear error if neither the criterion nor the plant names any."""
        angles, rates = self.angles, self.rates
        if angles is None or rates is None:
            from .plants.base import describe

            if plant is None:
                raise ValueError("Upright: give the plant, or angles= and rates=")
            info = describe(plant)
            angles = info.angle_indices if angles is None else tuple(angles)
            rates = (
                (info.rate_indices if self.angles is None else tuple(i + info.state_dim // 2 for i in angles))
                if rates is None
                else tuple(rates)
            )
        if not angles:
            raise ValueError(
                f"Upright: {type(plant).__name__} declares no angle_indices; give Upright(angles=..., rates=...)"
            )
        if len(angles) != len(rates):
            raise ValueError(f"Upright: angles {angles} and rates {rates} must be as many")
        return tuple(angles), tuple(rates)

    def within(self, traj: Trajectory, plant: Any = None) -> jax.Array:
        """Per sample: every judged angle within ``angle_tol`` and its rate within ``rate_tol``, shape ``xs.shape[:-1]``."""
        angles, rates = self.indices(plant)
        xs = traj.xs
        return jnp.all(jnp.abs(wrap_angle(xs[..., jnp.asarray(angles)])) < self.angle_tol, axis=-1) & jnp.all(
            jnp.abs(xs[..., jnp.asarray(rates)]) < self.rate_tol, axis=-1
        )

    def settling_time(self, traj: Trajectory, plant: Any = None) -> jax.Array:
        """First time from which every judged angle and rate stays within tolerance to the end (s); ``inf`` if never.

        The same band as the success test, so a trajectory that settles
        before ``t_end - window`` succeeds.
        """
        inside = self.within(traj, plant) & jnp.all(jnp.isfinite(traj.xs), axis=-1)
        ts = jnp.broadcast_to(jnp.asarray(traj.ts), inside.shape)
        T1 = inside.shape[-1]
        last_outside = jnp.max(jnp.where(~inside, jnp.arange(T1), -1), axis=-1)
        idx = jnp.minimum(last_outside + 1, T1 - 1)
        t = jnp.take_along_axis(ts, idx[..., None], axis=-1)[..., 0]
        return jnp.where(last_outside == T1 - 1, jnp.inf, t)

    def __call__(self, traj: Trajectory, plant: Any = None) -> jax.Array:
        """Success per trajectory: bool array of shape ``traj.xs.shape[:-2]``."""
        angles, rates = self.indices(plant)
        xs, ts = traj.xs, jnp.asarray(traj.ts)
        ts = jnp.broadcast_to(ts, xs.shape[:-1])
        # The last window/Δ samples (Δ the recording interval), and never more than
        # half of the trajectory, so a short rollout is not judged on its initial state.
        span = ts[..., -1:] - ts[..., :1]
        delta = span / max(xs.shape[-2] - 1, 1)
        window = jnp.minimum(self.window, 0.5 * span)
        in_window = ts > ts[..., -1:] - window + 0.5 * delta
        ok = self.within(traj, plant)
        finite = jnp.all(jnp.isfinite(xs), axis=(-2, -1))
        success = finite & jnp.all(ok | ~in_window, axis=-1)
        if self.position_limit is not None:
            positions = self.positions(xs.shape[-1], angles)
            if positions:
                inside = jnp.all(jnp.abs(xs[..., jnp.asarray(positions)]) <= self.position_limit, axis=(-2, -1))
                success = success & inside
        return success

    @staticmethod
    def positions(n: int, angles: Sequence[int]) -> tuple[int, ...]:
        """The position states that are not angles: the first ``n/2`` states without ``angles``."""
        return tuple(i for i in range(n // 2) if i not in tuple(angles))
