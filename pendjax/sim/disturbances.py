"""Exogenous disturbances as functions of time (pytrees, so they batch and differentiate).

The unit is the plant's disturbance input: a force on the cart in N for
:class:`~pendjax.plants.CartPole`, a torque on the pendulum for
:class:`~pendjax.plants.ReactionWheel`.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._pytree import param, pytree_dataclass

__all__ = ["Disturbance", "NoDisturbance", "Step", "Pulse", "Impulse", "SumOf"]


class Disturbance:
    """Base class: ``d(t)``."""

    def __call__(self, t):
        raise NotImplementedError


@pytree_dataclass
class NoDisturbance(Disturbance):
    """``d(t) = 0``."""

    def __call__(self, t):
        return jnp.zeros_like(t)


@pytree_dataclass
class Step(Disturbance):
    """``d(t) = magnitude`` for ``t ≥ start``, else 0 (a constant disturbance)."""

    magnitude: float = param(doc="disturbance level")
    start: float = param(0.0, unit="s", constraint="nonnegative")

    def __call__(self, t):
        return jnp.where(t >= self.start, self.magnitude, 0.0) * jnp.ones_like(t)


@pytree_dataclass
class Pulse(Disturbance):
    """``d(t) = magnitude`` for ``start ≤ t < start + duration``, else 0."""

    magnitude: float = param(doc="disturbance level")
    start: float = param(0.0, unit="s", constraint="nonnegative")
    duration: float = param(0.1, unit="s", constraint="positive")

    def __call__(self, t):
        on = (t >= self.start) & (t < self.start + self.duration)
        return jnp.where(on, self.magnitude, 0.0) * jnp.ones_like(t)


@pytree_dataclass
class Impulse(Disturbance):
    """An impulse of ``area`` (N s for a cart force) at ``time``, spread over ``width``.

    A fixed-step integrator cannot apply a Dirac; this is the pulse of height
    ``area / width``. Set ``width`` to the integration step (or a multiple) so
    the pulse covers whole steps; the response converges to that of a true
    impulse as ``width → 0``.
    """

    area: float = param(doc="impulse")
    time: float = param(0.0, unit="s", constraint="nonnegative")
    width: float = param(1e-3, unit="s", constraint="positive")

    def __call__(self, t):
        on = (t >= self.time) & (t < self.time + self.width)
        return jnp.where(on, self.area / self.width, 0.0) * jnp.ones_like(t)


@pytree_dataclass
class SumOf(Disturbance):
    """The sum of several disturbances."""

    parts: tuple

    def __call__(self, t):
        total = jnp.zeros_like(t)
        for part in self.parts:
            total = total + part(t)
        return total
