"""Swing-up laws: the 000 bang-bang, the Åström–Furuta energy law and the speed-gradient law (003)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from .._pytree import param, pytree_dataclass, static_field
from ..actuators import saturate, saturate_softplus, smooth_sign
from ..plants.cartpole import THETA, THETA_DOT, X_DOT, CartPole
from ._model import affine_split, sign_nonzero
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
    ``smooth=True`` uses ``tanh(sharpness θ̇)``.
    """

    u_max: float | jax.Array = param(default=0.45, unit="N", constraint="positive")
    smooth: bool = static_field(default=False)
    sharpness: float = param(default=20.0, unit="s/rad", constraint="positive")

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        w = x[THETA_DOT]
        s = smooth_sign(w, self.sharpness) if self.smooth else sign_nonzero(w)
        return jnp.reshape(self.u_max * s, (1,))


@pytree_dataclass
class EnergySwingUp(Controller):
    r"""Åström–Furuta energy control (003, eq. 9), as a cart acceleration mapped to the input.

    ``a = sat_{n g}(k (E - E0) sign(θ̇ cos θ))`` with the pendulum energy
    ``E = ½ J_p θ̇² + m g l (cos θ - 1)`` of the nominal model (0 upright,
    ``-2 m g l`` hanging). Since ``dE/dt = -m l θ̇ cos θ ẍ`` (plus friction),
    the acceleration pushes the energy towards ``E0``. The acceleration is
    turned into a force, or a motor command, through the nominal model
    (:func:`force_for_acceleration`). ``sign(0)`` is taken as 1 so the law
    starts from rest hanging; ``smooth=True`` uses ``tanh(sharpness θ̇ cos θ)``
    and the softplus saturation with the same sharpness.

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
    """

    model: CartPole
    k: float | jax.Array = param(default=50.0, constraint="positive")
    n: float | jax.Array = param(default=0.5, constraint="positive")
    E0: float = param(default=0.0, unit="J")
    k_x: float | jax.Array = param(default=0.0, unit="1/s^2", constraint="nonnegative")
    k_v: float | jax.Array = param(default=0.0, unit="1/s", constraint="nonnegative")
    smooth: bool = static_field(default=False)
    sharpness: float = param(default=20.0, constraint="positive")

    def acceleration(self, t: float | jax.Array, x: jax.Array) -> jax.Array:
        """The commanded cart acceleration in m/s²."""
        E = self.model.pendulum_energy(x)
        z = x[THETA_DOT] * jnp.cos(x[THETA])
        a_max = self.n * self.model.g
        centring = -self.k_x * x[0] - self.k_v * x[X_DOT]
        if self.smooth:
            return saturate_softplus(
                self.k * (E - self.E0) * smooth_sign(z, self.sharpness) + centring, a_max, self.sharpness
            )
        return saturate(self.k * (E - self.E0) * sign_nonzero(z) + centring, a_max)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return force_for_acceleration(self.model, x, self.acceleration(t, x))


@pytree_dataclass
class SpeedGradient(Controller):
    r"""The speed-gradient energy law (003, eqs. 10-11): ``a = sat_{n g}(k (E - E0) θ̇ cos θ)``.

    ``u = -k gᵀ ∂V/∂x`` with ``V = (E - E0)²/2`` gives an acceleration
    proportional to ``(E - E0) θ̇ cos θ``; it is smooth (no sign), slow where
    ``θ̇ cos θ`` is small, and saturated at ``n g``. Mapped to the input as
    :class:`EnergySwingUp`.
    """

    model: CartPole
    k: float | jax.Array = param(default=50.0, constraint="positive")
    n: float | jax.Array = param(default=0.5, constraint="positive")
    E0: float = param(default=0.0, unit="J")
    smooth: bool = static_field(default=False)
    sharpness: float = param(default=20.0, constraint="positive")

    def acceleration(self, t: float | jax.Array, x: jax.Array) -> jax.Array:
        E = self.model.pendulum_energy(x)
        a = self.k * (E - self.E0) * x[THETA_DOT] * jnp.cos(x[THETA])
        a_max = self.n * self.model.g
        return saturate_softplus(a, a_max, self.sharpness) if self.smooth else saturate(a, a_max)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return force_for_acceleration(self.model, x, self.acceleration(t, x))
