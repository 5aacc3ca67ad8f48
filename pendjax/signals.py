"""Signals: pure functions of time, used both as references and as disturbances.

A reference ``θ_r(t)`` fed to a control law and a disturbance ``d(t)`` acting
on a plant are the same idea: a pytree with ``__call__(t)`` (and, for the
feedforward of model-based laws, ``rate(t)`` and ``accel(t)``). Being
pytrees, signals batch (``vmap`` over pulse heights) and differentiate
(gradients with respect to a step's size). Anything callable as ``s(t)``
follows the protocol; :class:`Signal` only supplies zero derivatives.

The unit is the consumer's: a force on the cart in N for a
:class:`~pendjax.plants.CartPole` disturbance, a torque on the pendulum for
:class:`~pendjax.plants.ReactionWheel`, an angle in rad for a reference.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from ._pytree import param, pytree_dataclass

__all__ = ["Signal", "Zero", "Constant", "Step", "SmoothStep", "Pulse", "Impulse", "Sum"]


class Signal:
    """Base class: ``s(t)``, with ``rate(t) = ṡ`` and ``accel(t) = s̈`` (zero unless a subclass knows better)."""

    def __call__(self, t: float | jax.Array) -> jax.Array:
        raise NotImplementedError

    def rate(self, t: float | jax.Array) -> jax.Array:
        return jnp.zeros_like(self(t))

    def accel(self, t: float | jax.Array) -> jax.Array:
        return jnp.zeros_like(self(t))


@pytree_dataclass
class Zero(Signal):
    """``s(t) = 0``: no disturbance."""

    def __call__(self, t: float | jax.Array) -> jax.Array:
        return jnp.zeros_like(t)


@pytree_dataclass
class Constant(Signal):
    """``s(t) = value`` (scalar or vector)."""

    value: object

    def __call__(self, t: float | jax.Array) -> jax.Array:
        return jnp.asarray(self.value) + 0.0 * t


@pytree_dataclass
class Step(Signal):
    """``before`` until ``start``, ``magnitude`` from then on (a set-point change or a constant disturbance).

    The derivatives are taken as 0: a set point that jumps. Scalars or
    vectors (``before`` broadcasts against ``magnitude``).
    """

    magnitude: object = param(doc="level from start on")
    start: float = param(default=0.0, unit="s", constraint="nonnegative")
    before: object = 0.0

    def __call__(self, t: float | jax.Array) -> jax.Array:
        return jnp.where(t >= self.start, jnp.asarray(self.magnitude), jnp.asarray(self.before)) * jnp.ones_like(t)


@pytree_dataclass
class SmoothStep(Signal):
    """``amplitude`` reached from 0 along a quintic over ``[start, start + duration]``.

    ``r = A (10 τ³ - 15 τ⁴ + 6 τ⁵)``, ``τ = clip((t - start)/duration, 0, 1)``:
    value, rate and acceleration are continuous, so the feedforward of a
    model-based law stays bounded. 002 moves the pendulum to 0.3 rad from
    t = 2 s and "avoids a sharp reference"; this is our reading of it.
    """

    amplitude: object
    start: float = param(default=0.0, unit="s", constraint="nonnegative")
    duration: float = param(default=1.0, unit="s", constraint="positive")

    def _tau(self, t):
        return jnp.clip((t - self.start) / self.duration, 0.0, 1.0)

    def __call__(self, t: float | jax.Array) -> jax.Array:
        s = self._tau(t)
        return jnp.asarray(self.amplitude) * s**3 * (10 - 15 * s + 6 * s**2)

    def rate(self, t: float | jax.Array) -> jax.Array:
        s = self._tau(t)
        inside = (t > self.start) & (t < self.start + self.duration)
        return jnp.where(inside, jnp.asarray(self.amplitude) * 30 * s**2 * (1 - s) ** 2 / self.duration, 0.0)

    def accel(self, t: float | jax.Array) -> jax.Array:
        s = self._tau(t)
        inside = (t > self.start) & (t < self.start + self.duration)
        return jnp.where(inside, jnp.asarray(self.amplitude) * 60 * s * (1 - s) * (1 - 2 * s) / self.duration**2, 0.0)


@pytree_dataclass
class Pulse(Signal):
    """``s(t) = magnitude`` for ``start ≤ t < start + duration``, else 0."""

    magnitude: float = param(doc="level")
    start: float = param(default=0.0, unit="s", constraint="nonnegative")
    duration: float = param(default=0.1, unit="s", constraint="positive")

    def __call__(self, t: float | jax.Array) -> jax.Array:
        on = (t >= self.start) & (t < self.start + self.duration)
        return jnp.where(on, self.magnitude, 0.0) * jnp.ones_like(t)


@pytree_dataclass
class Impulse(Signal):
    """An impulse of ``area`` (N s for a cart force) at ``time``, spread over ``width``.

    A fixed-step integrator cannot apply a Dirac; this is the pulse of height
    ``area / width``. Set ``width`` to the integration step (or a multiple) so
    the pulse covers whole steps; the response converges to that of a true
    impulse as ``width → 0``.
    """

    area: float = param(doc="impulse")
    time: float = param(default=0.0, unit="s", constraint="nonnegative")
    width: float = param(default=1e-3, unit="s", constraint="positive")

    def __call__(self, t: float | jax.Array) -> jax.Array:
        on = (t >= self.time) & (t < self.time + self.width)
        return jnp.where(on, self.area / self.width, 0.0) * jnp.ones_like(t)


@pytree_dataclass
class Sum(Signal):
    """The sum of several signals (any callables of t)."""

    parts: tuple

    def __call__(self, t: float | jax.Array) -> jax.Array:
        total = jnp.zeros_like(t)
        for part in self.parts:
            total = total + part(t)
        return total

    def rate(self, t: float | jax.Array) -> jax.Array:
        return sum((_rate(p, t) for p in self.parts), jnp.zeros_like(t))

    def accel(self, t: float | jax.Array) -> jax.Array:
        return sum((_accel(p, t) for p in self.parts), jnp.zeros_like(t))


def _rate(signal, t):
    return signal.rate(t) if hasattr(signal, "rate") else jnp.zeros_like(jnp.asarray(signal(t)))


def _accel(signal, t):
    return signal.accel(t) if hasattr(signal, "accel") else jnp.zeros_like(jnp.asarray(signal(t)))


def derivatives(signal: Callable[[Any], Any], t: float | jax.Array) -> tuple[Any, jax.Array, jax.Array]:
    """``(s(t), ṡ(t), s̈(t))`` of any signal; a plain callable has zero derivatives."""
    return signal(t), _rate(signal, t), _accel(signal, t)
