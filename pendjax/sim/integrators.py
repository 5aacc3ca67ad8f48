"""Fixed-step explicit integrators on pytree states.

Each step takes ``f(t, y) -> (ẏ, aux)`` and returns ``(y_next, aux)`` where
``aux`` is the value at the first stage, ``(t, y)`` (the rollout records the
control input there without evaluating the law twice).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

__all__ = ["euler_step", "rk4_step", "INTEGRATORS"]


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def euler_step(f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
    """Forward Euler: ``y + dt f(t, y)``."""
    k1, aux = f(t, y)
    return _axpy(dt, k1, y), aux


def rk4_step(f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
    """Classical fourth-order Runge–Kutta step."""
    k1, aux = f(t, y)
    k2, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k1, y))
    k3, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k2, y))
    k4, _ = f(t + dt, _axpy(dt, k3, y))
    y_next = jax.tree.map(lambda yi, a, b, c, d: yi + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + d), y, k1, k2, k3, k4)
    return y_next, aux


INTEGRATORS = {"rk4": rk4_step, "euler": euler_step}
