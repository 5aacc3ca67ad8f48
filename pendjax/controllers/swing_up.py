"""Swing-up laws: the 000 bang-bang, the Åström–Furuta energy law and the speed-gradient law (003)."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from .._pytree import param, pytree_dataclass
from ..actuators import Hard, Smoothing
from ..plants.cartpole import THETA, THETA_DOT, X_DOT, CartPole
from ._model import affine_split
from .base import Controller

__all__ = ["BangBang", "EnergySwingUp", "SpeedGradient", "force_for_acceleration"]


def force_for_acceleration(model: CartPole, x: jax.Array, accel: ArrayLike) -> jax.Array:
    """The input (force, or motor command for a motor model) that gives cart acceleration ``accel``.

    ``ẍ = f_x(x) + g_x(x) u`` on the nominal model, so ``u = (a - f_x) / g_x``;
    ``g_x > 0`` for every cart-pole (and ``p1 > 0``), so no guard is needed.
    """
    f0, gu = affine_split(model, x)
    return jnp.reshape((accel - f0[X_DOT]) / gu[X_DOT], (1,))


@pytree_dataclass
class BangBang(Controller):
    """000's swing-up: full force in the direction of the pendulum's swing.

    ``u = u_max sign(θ̇)``. The document writes ``u = -u_max sign(θ̇)`` in its
    own sign of θ, which is the opposite of ours (:data:`~pendjax.plants.FRAME_000`);
    either way the push follows the swing near the bottom, pumping energy.
    ``smoothing=Smooth(k)`` uses ``tanh(k θ̇)`` (``k`` in s/rad); the default
    :class:`~pendjax.actuators.Hard` takes ``sign(0)`` as 1.
    """

    u_max: float | jax.Array = param(default=0.45, unit="N", constraint="positive")
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return jnp.reshape(self.u_max * self.smoothing.sign(x[THETA_DOT], at_zero=1.0), (1,))


@pytree_dataclass
class EnergySwingUp(Controller):
    r"""Åström–Furuta energy control (003, eq. 9), as a cart acceleration mapped to the input.

    ``a = sat_{n g}(k (E - E0) sign(θ̇ cos θ))`` with the pendulum energy
    ``E = ½ J_p θ̇² + m g l (cos θ - 1)`` of the nominal model (0 upright,
    ``-2 m g l`` hanging). Since ``dE/dt = -m l θ̇ cos θ ẍ`` (plus friction),
    the acceleration pushes the energy towards ``E0``. The acceleration is
    turned into a force, or a motor command, through the nominal model
    (:func:`force_for_acceleration`). ``sign(0)`` is taken as 1 so the law
    starts from rest hanging; ``smoothing=Smooth(k)`` uses ``tanh(k θ̇ cos θ)``
    and its smooth clip (softplus by default) with the same sharpness.

    Parameters
    ----------
    model : CartPole
    k : float
        Energy gain, in m/s² per J.
    n : float
        Acceleration limit in units of g (``u_max = n g``).
    E0 : float
        Target energy in J (0: the upright's).
    k_x, k_v : float
        Cart-centring terms ``-k_x x - k_v ẋ`` added to the acceleration
        (003's eq. 13 adds them to the energy term), so the cart does not
        wander off a finite rail while pumping; 0 by default (the pure law).
    smoothing : Hard or Smooth
        The sign and the acceleration limit: hard (default) or smooth surrogates.
    """

    model: CartPole
    k: float | jax.Array = param(default=50.0, constraint="positive")
    n: float | jax.Array = param(default=0.5, constraint="positive")
    E0: float = param(default=0.0, unit="J")
    k_x: float | jax.Array = param(default=0.0, unit="1/s^2", constraint="nonnegative")
    k_v: float | jax.Array = param(default=0.0, unit="1/s", constraint="nonnegative")
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)

    def acceleration(self, t: float | jax.Array, x: jax.Array) -> jax.Array:
        """The commanded cart acceleration in m/s²."""
        E = self.model.pendulum_energy(x)
        z = x[THETA_DOT] * jnp.cos(x[THETA])
        a_max = self.n * self.model.g
        centring = -self.k_x * x[0] - self.k_v * x[X_DOT]
        return self.smoothing.clip(self.k * (E - self.E0) * self.smoothing.sign(z, at_zero=1.0) + centring, a_max)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return force_for_acceleration(self.model, x, self.acceleration(t, x))


@pytree_dataclass
class SpeedGradient(Controller):
    r"""The speed-gradient energy law (003, eqs. 10-11): ``a = sat_{n g}(k (E - E0) θ̇ cos θ)``.

    ``u = -k gᵀ ∂V/∂x`` with ``V = (E - E0)²/2`` gives an acceleration
    proportional to ``(E - E0) θ̇ cos θ``; it is smooth (no sign), slow where
    ``θ̇ cos θ`` is small, and saturated at ``n g``. Mapped to the input as
    :class:`EnergySwingUp`; ``smoothing=Smooth(k)`` makes the limit smooth.
    """

    model: CartPole
    k: float | jax.Array = param(default=50.0, constraint="positive")
    n: float | jax.Array = param(default=0.5, constraint="positive")
    E0: float = param(default=0.0, unit="J")
    smoothing: Smoothing = dataclasses.field(default_factory=Hard)

    def acceleration(self, t: float | jax.Array, x: jax.Array) -> jax.Array:
        E = self.model.pendulum_energy(x)
        a = self.k * (E - self.E0) * x[THETA_DOT] * jnp.cos(x[THETA])
        a_max = self.n * self.model.g
        return self.smoothing.clip(a, a_max)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return force_for_acceleration(self.model, x, self.acceleration(t, x))
