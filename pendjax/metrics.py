"""Performance measures of trajectories (hard, for reporting).

All functions take time-major arrays and reduce over time; they broadcast
over leading batch axes.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["ise", "iae", "itae", "total_variation", "settling_time", "upright_at_end", "wrap_angle"]


def wrap_angle(theta):
    """Angle wrapped to ``[-π, π)``: upright is 0 whichever way round the pendulum went."""
    return (theta + jnp.pi) % (2 * jnp.pi) - jnp.pi


def _trapezoid(y, ts):
    dt = jnp.diff(ts, axis=-1)
    return jnp.sum(0.5 * (y[..., 1:] + y[..., :-1]) * dt, axis=-1)


def ise(ts, e):
    """Integral of the squared error ``∫ e² dt`` (trapezoidal); ``e`` shape (..., T+1)."""
    return _trapezoid(e**2, ts)


def iae(ts, e):
    """Integral of the absolute error ``∫ |e| dt``."""
    return _trapezoid(jnp.abs(e), ts)


def itae(ts, e):
    """Integral of time times absolute error ``∫ t |e| dt``."""
    return _trapezoid(ts * jnp.abs(e), ts)


def total_variation(u):
    """``Σ |u_{k+1} - u_k|`` over time, axis -2 of (..., T, m), summed over inputs: chattering."""
    return jnp.sum(jnp.abs(jnp.diff(u, axis=-2)), axis=(-2, -1))


def settling_time(ts, e, band):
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


def upright_at_end(xs, angle_index, velocity_index, angle_tol=0.05, rate_tol=0.5, window=100):
    """True where the pendulum stayed near upright over the last ``window`` samples.

    ``|wrap(θ)| < angle_tol`` rad and ``|θ̇| < rate_tol`` rad/s throughout the
    window, and the whole trajectory is finite.
    """
    theta = wrap_angle(xs[..., -window:, angle_index])
    rate = xs[..., -window:, velocity_index]
    finite = jnp.all(jnp.isfinite(xs), axis=(-2, -1))
    return finite & jnp.all(jnp.abs(theta) < angle_tol, axis=-1) & jnp.all(jnp.abs(rate) < rate_tol, axis=-1)
