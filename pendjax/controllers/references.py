"""Reference signals: pure functions of time with their first two derivatives (for feedforward)."""

from __future__ import annotations

import jax.numpy as jnp

from .._pytree import param, pytree_dataclass

__all__ = ["Reference", "Constant", "Step", "SmoothStep"]


class Reference:
    """``r(t)`` with ``rate(t) = ṙ`` and ``accel(t) = r̈``; scalar or vector valued."""

    def __call__(self, t):
        raise NotImplementedError

    def rate(self, t):
        return jnp.zeros_like(self(t))

    def accel(self, t):
        return jnp.zeros_like(self(t))


@pytree_dataclass
class Constant(Reference):
    """``r(t) = value``."""

    value: object

    def __call__(self, t):
        return jnp.asarray(self.value) + 0.0 * t


@pytree_dataclass
class Step(Reference):
    """``before`` until ``time``, then ``after`` (derivatives taken as 0: a set-point change)."""

    before: object
    after: object
    time: float = param(0.0, unit="s", constraint="nonnegative")

    def __call__(self, t):
        return jnp.where(t >= self.time, jnp.asarray(self.after), jnp.asarray(self.before))


@pytree_dataclass
class SmoothStep(Reference):
    """``amplitude`` reached from 0 along a quintic over ``[start, start + duration]``.

    ``r = A (10 τ³ - 15 τ⁴ + 6 τ⁵)``, ``τ = clip((t - start)/duration, 0, 1)``:
    value, rate and acceleration are continuous, so the feedforward of a
    model-based law stays bounded. 002 moves the pendulum to 0.3 rad from
    t = 2 s and "avoids a sharp reference"; this is our reading of it.
    """

    amplitude: object
    start: float = param(0.0, unit="s", constraint="nonnegative")
    duration: float = param(1.0, unit="s", constraint="positive")

    def _tau(self, t):
        return jnp.clip((t - self.start) / self.duration, 0.0, 1.0)

    def __call__(self, t):
        s = self._tau(t)
        return jnp.asarray(self.amplitude) * s**3 * (10 - 15 * s + 6 * s**2)

    def rate(self, t):
        s = self._tau(t)
        inside = (t > self.start) & (t < self.start + self.duration)
        return jnp.where(inside, jnp.asarray(self.amplitude) * 30 * s**2 * (1 - s) ** 2 / self.duration, 0.0)

    def accel(self, t):
        s = self._tau(t)
        inside = (t > self.start) & (t < self.start + self.duration)
        return jnp.where(inside, jnp.asarray(self.amplitude) * 60 * s * (1 - s) * (1 - 2 * s) / self.duration**2, 0.0)
