"""Helpers shared by the model-based laws."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from .. import fastmath
from ..actuators import saturate, smooth_sign


def affine_split(model: Any, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``ẋ = f(x) + g(x) u`` of a single-input plant model, from two evaluations (exact: the models are affine in u)."""
    # The probe inputs take x's dtype: a default-dtype zeros(1) is float64 under x64 and would promote a
    # float32 rollout to float64 (the scan carry then changes type).
    dtype = jnp.result_type(x, float)
    f0 = model.dynamics(x, jnp.zeros(1, dtype))
    return f0, model.dynamics(x, jnp.ones(1, dtype)) - f0


def guarded(gain: jax.Array, floor: ArrayLike) -> jax.Array:
    """``gain`` kept away from 0 (same sign, magnitude at least ``floor``): the guard of 1/g near cos θ = 0."""
    sign = jnp.where(gain >= 0, 1.0, -1.0)
    return sign * jnp.maximum(jnp.abs(gain), floor)


def switch(s: jax.Array, eps: ArrayLike, kind: str, sharpness: ArrayLike) -> jax.Array:
    """The switching function of a sliding-mode law.

    ``"sign"``: ``sign(s)`` (hard); ``"sat"``: ``sat(s/ε)`` (boundary layer);
    ``"tanh"``: ``tanh(s/ε)``; ``"smooth_sign"``: ``tanh(sharpness · s)``
    (the smooth surrogate of ``"sign"``).
    """
    if kind == "sign":
        return jnp.sign(s)
    if kind == "sat":
        return saturate(s / eps, 1.0)
    if kind == "tanh":
        return fastmath.tanh(s / eps)
    if kind == "smooth_sign":
        return smooth_sign(s, sharpness)
    raise ValueError(f"switching must be 'sign', 'sat', 'tanh' or 'smooth_sign', got {kind!r}")


def sign_nonzero(z: jax.Array) -> jax.Array:
    """``sign(z)`` with ``sign(0) = 1``: a swing-up law must push even from rest."""
    return jnp.where(z >= 0, 1.0, -1.0)
