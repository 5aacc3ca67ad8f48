"""Helpers shared by the model-based laws."""

from __future__ import annotations

from typing import Any, ClassVar

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from .. import fastmath
from .._pytree import param, pytree_dataclass
from ..actuators import Surrogate, saturate, smooth_sign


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


@pytree_dataclass
class SignSwitching(Surrogate):
    """The ideal sliding-mode switch ``sign(s)`` (hard; chatters)."""

    def __call__(self, s: jax.Array, eps: ArrayLike) -> jax.Array:
        return jnp.sign(s)


@pytree_dataclass
class BoundaryLayer(Surrogate):
    """The classical boundary layer ``sat(s/ε)`` (hard: the truth of a boundary-layer law)."""

    def __call__(self, s: jax.Array, eps: ArrayLike) -> jax.Array:
        return saturate(s / eps, 1.0)


@pytree_dataclass
class TanhLayer(Surrogate):
    """``tanh(s/ε)``: the smooth surrogate of :class:`BoundaryLayer` (its hard counterpart)."""

    is_smooth: ClassVar[bool] = True

    def __call__(self, s: jax.Array, eps: ArrayLike) -> jax.Array:
        return fastmath.tanh(s / eps)

    def hard(self) -> BoundaryLayer:
        return BoundaryLayer()


@pytree_dataclass
class SmoothSignSwitching(Surrogate):
    """``tanh(sharpness · s)``: the smooth surrogate of :class:`SignSwitching`."""

    is_smooth: ClassVar[bool] = True
    sharpness: float | jax.Array = param(default=50.0, constraint="positive")

    def __call__(self, s: jax.Array, eps: ArrayLike) -> jax.Array:
        return smooth_sign(s, self.sharpness)

    def hard(self) -> SignSwitching:
        return SignSwitching()


def sign_nonzero(z: jax.Array) -> jax.Array:
    """``sign(z)`` with ``sign(0) = 1``: a swing-up law must push even from rest."""
    return jnp.where(z >= 0, 1.0, -1.0)
