"""Supervisors that hand over between swing-up and stabilisation.

Hard switches for truth, smooth blends for gradients.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from .._pytree import param, pytree_dataclass, static_field
from ..actuators import Hard, Saturation, Smoothing, blend
from .base import Controller

__all__ = ["AngleSwitch", "EnergySupervisor"]


@pytree_dataclass
class AngleSwitch(Controller):
    r"""Stabiliser inside ``|θ| < θ_s`` (wrapped), swing-up outside (000: θ_s = 30°).

    The test is ``cos θ > cos θ_s``, which wraps by itself. Hard (the
    default ``smoothing``): a switch; ``smoothing=Smooth(k)``: the weight
    ``σ(k (cos θ - cos θ_s))`` blends the two laws. The saturation, if any, acts on the result (the 0.45 N limit of 000
    applies to both laws).

    Parameters
    ----------
    stabilizer, swing_up : Controller
        Stateless continuous laws.
    theta_s : float
        Capture half-angle in rad.
    angle_index : int
        Static: where θ is in the state.
    """

    stabilizer: Controller
    swing_up: Controller
    theta_s: float = param(default=0.5235987755982988, unit="rad", constraint="positive")
    angle_index: int = static_field(default=1)
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)
    saturation: Saturation | None = None

    def weight(self, x: jax.Array) -> jax.Array:
        """1 where the stabiliser acts, 0 where the swing-up does (in between when smooth)."""
        margin = jnp.cos(x[self.angle_index]) - jnp.cos(self.theta_s)
        return self.smoothing.step(margin)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        w = self.weight(x)
        u = blend(w, self.stabilizer.output(t, x, ()), self.swing_up.output(t, x, ()))
        return u if self.saturation is None else self.saturation(u)


@pytree_dataclass
class EnergySupervisor(Controller):
    r"""003's supervisor: stabilise near upright, coast when the energy suffices, else pump.

    1. ``|θ| < Δθ`` (as ``cos θ > cos Δθ``): the stabiliser;
    2. else, if the pendulum energy ``E ≥ E_coast`` (default 0, the
       upright's): ``u = 0``, let it rise;
    3. else the pumping law (a swing-up controller).

    ``smoothing=Smooth(k)``: the two decisions become sigmoid weights,
    ``σ(k (cos θ - cos Δθ))`` and ``σ((k/50) (E - E_coast)/energy_scale)``.

    Parameters
    ----------
    model : Plant
        Nominal model, for ``pendulum_energy``.
    stabilizer, pump : Controller
    capture_angle : float
        Δθ in rad.
    E_coast : float
        Energy above which the supervisor coasts, J.
    energy_scale : float
        Energy unit of the smooth coast decision (J).
    """

    model: Any
    stabilizer: Controller
    pump: Controller
    capture_angle: float | jax.Array = param(default=0.35, unit="rad", constraint="positive")
    E_coast: float = param(default=0.0, unit="J")
    energy_scale: float | jax.Array = param(default=0.01, unit="J", constraint="positive")
    angle_index: int = static_field(default=1)
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)
    saturation: Saturation | None = None

    def weights(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(w_stabilise, w_coast)`` in [0, 1]."""
        near = jnp.cos(x[self.angle_index]) - jnp.cos(self.capture_angle)
        enough = (self.model.pendulum_energy(x) - self.E_coast) / self.energy_scale
        # The energy decision is in units of energy_scale, 50 times coarser than the angle's in cos.
        return self.smoothing.step(near), self.smoothing.step(enough, gain=1.0 / 50.0)

    def mode(self, x: jax.Array) -> jax.Array:
        """0 pump, 1 coast, 2 stabilise: the hard decision, for reporting."""
        near = jnp.cos(x[self.angle_index]) > jnp.cos(self.capture_angle)
        enough = self.model.pendulum_energy(x) >= self.E_coast
        return jnp.where(near, 2, jnp.where(enough, 1, 0))

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        w_stab, w_coast = self.weights(x)
        pump = self.pump.output(t, x, ())
        swing = blend(w_coast, jnp.zeros_like(pump), pump)
        u = blend(w_stab, self.stabilizer.output(t, x, ()), swing)
        return u if self.saturation is None else self.saturation(u)
