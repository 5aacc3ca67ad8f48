"""The 002 document's nonlinear laws for the cart-pole: sliding mode and feedback linearisation.

Both use the equivalent control of the *nominal* model the controller
carries (``θ̈ = h(x) + g(x) u``, ``ẍ = f_x(x) + g_x(x) u``, taken from the
model's own affine split, so any :class:`~pendjax.plants.CartPole`, with
inertia, friction or a motor stage, works), not of the simulated plant.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Self

import jax
import jax.numpy as jnp

from .._pytree import param, pytree_dataclass, static_field
from ..actuators import Saturation
from ..plants.cartpole import THETA, THETA_DOT, X_DOT, CartPole, X
from ..signals import derivatives
from ._model import BoundaryLayer, affine_split, guarded
from .base import Controller

__all__ = ["SlidingMode", "FeedbackLinearization"]


_SWITCHING_ERROR = (
    "SlidingMode.switching must be a switching function (s, eps) -> value: BoundaryLayer(), "
    "SignSwitching(), TanhLayer(), SmoothSignSwitching(sharpness) or your own; got {!r}"
)


def _reference(ref, t):
    if ref is None:
        return 0.0, 0.0, 0.0
    return derivatives(ref, t)


def _pendulum_terms(model, x, guard_angle):
    f0, gu = affine_split(model, x)
    # 1/g blows up as cos θ → 0 (the input cannot move θ̈ there): keep |g| at
    # least its value at the guard angle, with the sign of cos θ.
    g_upright = affine_split(model, jnp.zeros_like(x))[1][THETA_DOT]
    g = guarded(gu[THETA_DOT], jnp.abs(g_upright) * jnp.cos(guard_angle))
    return f0, gu, g


@pytree_dataclass
class SlidingMode(Controller):
    r"""Sliding-mode control of pendulum and cart (002), combined into one input.

    Pendulum surface ``s = λ e + ė`` with ``e = θ - θ_r(t)``: the equivalent
    control makes ``ṡ = -K_θ σ(s)``::

        u_θ = (θ̈_r - λ ė - h(x) - K_θ σ(s)) / g(x)

    Cart surface ``s_x = β x + ẋ`` with ``ṡ_x = -K_x σ(s_x)``::

        u_x = (-β ẋ - f_x(x) - K_x σ(s_x)) / g_x(x)

    ``σ`` is ``sign`` (hard), the boundary layer ``sat(s/ε)``, or ``tanh(s/ε)``.

    **How the two are combined, and why.** The document applies "another"
    law to the cart without saying how the two share one input. Their sum
    ``u_θ + u_x`` is unstable for every switching gain (linearised, checked):
    the cart law pushes the cart home directly, which tips the pendulum away,
    a non-minimum-phase coupling. A single combined surface
    ``s + α s_x`` has unstable sliding dynamics for every α when β = 5. The
    law here is ``u = u_θ - u_x``: the pendulum loop dominates, and the cart
    term, entering with the opposite sign, makes the pendulum lean so that
    the cart returns. With the document's λ = 3, β = 5, ε = 0.7 and
    ``K_θ = 10``, ``K_x = 0.5`` (the document gives no K) the linearised
    closed loop has its slowest pole at -1.2.

    The document's equation (22) also writes ``-K sign(s)`` outside the
    division by ``g(x)``; since ``g < 0`` upright, that sign makes ``ṡ`` grow
    with ``s``. Here it is inside, so ``ṡ = -K σ(s)`` for either sign of cos θ.

    Parameters
    ----------
    model : CartPole
        The nominal model the law was designed on.
    lam, beta : float
        Surface slopes λ (1/s) and β (1/s).
    K_theta, K_x : float
        Switching gains (rad/s², m/s²).
    eps : float
        Boundary-layer width ε of ``"sat"`` and ``"tanh"``.
    switching : callable ``(s, ε) -> σ(s)``
        The switching function: :class:`BoundaryLayer` (``sat(s/ε)``, the
        default), :class:`SignSwitching` (``sign(s)``), or their smooth
        surrogates :class:`TanhLayer` (``tanh(s/ε)``) and
        :class:`SmoothSignSwitching` (``tanh(sharpness·s)``), which
        :func:`~pendjax.actuators.harden` turns back into the hard ones;
        or any callable of that signature.
    reference : signal, optional
        Pendulum angle reference θ_r(t) (rad); its rate and acceleration are fed forward.
    saturation : Saturation, optional
        Actuator limit.
    guard_angle : float
        ``|g(x)|`` is kept at least its value at this angle (rad, default 80°).
    cart_loop : bool
        Static. ``False`` drops ``u_x``: the pendulum alone, as in the
        document's reference-tracking experiment.
    feedforward : bool
        Static. Use the reference's rate and acceleration (in ``s`` and the
        equivalent control); ``False`` is the document's ``s = λ e + θ̇``.
    """

    model: CartPole
    lam: float = param(default=3.0, unit="1/s", constraint="positive")
    beta: float = param(default=5.0, unit="1/s", constraint="positive")
    K_theta: float = param(default=20.0, unit="rad/s^2", constraint="nonnegative")
    K_x: float = param(default=0.5, unit="m/s^2", constraint="nonnegative")
    eps: float = param(default=0.7, constraint="positive")
    switching: Any = dataclasses.field(default_factory=BoundaryLayer)
    reference: object | None = None
    saturation: Saturation | None = None
    guard_angle: float = param(default=1.3962634015954636, unit="rad", constraint="positive")
    cart_loop: bool = static_field(default=True)
    feedforward: bool = static_field(default=True)

    def __post_init__(self):
        # Only the word is refused here: JAX rebuilds this pytree through __init__ with placeholders (a plain
        # function given as switching is a leaf), so that callable() waits for check().
        if isinstance(self.switching, str):
            raise ValueError(_SWITCHING_ERROR.format(self.switching))

    def check(self) -> Self:
        """Validate the parameters and the switching function; return ``self``."""
        if not callable(self.switching):
            raise ValueError(_SWITCHING_ERROR.format(self.switching))
        return super().check()

    def _ref(self, t):
        r, r_dot, r_ddot = _reference(self.reference, t)
        return (r, r_dot, r_ddot) if self.feedforward else (r, 0.0, 0.0)

    def surfaces(self, t: float | jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``(s, s_x)``: the pendulum and cart sliding variables."""
        r, r_dot, _ = self._ref(t)
        return self.lam * (x[THETA] - r) + (x[THETA_DOT] - r_dot), self.beta * x[X] + x[X_DOT]

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        r, r_dot, r_ddot = self._ref(t)
        f0, gu, g = _pendulum_terms(self.model, x, self.guard_angle)
        s, s_x = self.surfaces(t, x)
        e_dot = x[THETA_DOT] - r_dot
        u_theta = (r_ddot - self.lam * e_dot - f0[THETA_DOT] - self.K_theta * self.switching(s, self.eps)) / g
        u = u_theta
        if self.cart_loop:
            u_x = (-self.beta * x[X_DOT] - f0[X_DOT] - self.K_x * self.switching(s_x, self.eps)) / gu[X_DOT]
            u = u_theta - u_x
        u = jnp.reshape(u, (1,))
        return u if self.saturation is None else self.saturation(u)


@pytree_dataclass
class FeedbackLinearization(Controller):
    r"""Input-output feedback linearisation of the pendulum angle (002), with a cart loop.

    ``θ̈ = h(x) + g(x) u`` is made ``θ̈ = v`` by ``u = (v - h)/g`` with
    ``v = θ̈_c - K1 (θ - θ_c) - K2 (θ̇ - θ̇_c)``. The cart loop sets the
    commanded angle ``θ_c = θ_r(t) - (K3 x + K4 ẋ)/g₀`` (``g₀`` gravity):
    to bring the cart back the pendulum must lean, and the linearised loop
    accelerates the cart by about ``g₀ θ``.

    The document's cart law is a second, separate linearisation with
    ``K3 = K4 = 20``; added to the pendulum law (with either sign or any
    weight) it is never stable, and in the cascade above ``K3 = K4`` puts
    a closed-loop pole at the origin. The preset keeps ``K1 = K2 = 20`` and
    uses ``K3 = 0.6``, ``K4 = 1.9`` (slowest pole -0.36, linearised). The
    rate of the cart term is not fed forward (``θ̇_c = θ̇_r``).

    Parameters
    ----------
    model : CartPole
        Nominal model.
    K1, K2 : float
        Pendulum gains (1/s², 1/s).
    K3, K4 : float
        Cart gains (1/s², 1/s).
    reference : signal, optional
        θ_r(t) in rad.
    feedforward : bool
        Static. Feed the reference's rate and acceleration forward (exact
        tracking on the nominal model); the document's ``v = K1 x1 + K2 x2``
        has none.
    saturation : Saturation, optional
    guard_angle : float
        As in :class:`SlidingMode`.
    """

    model: CartPole
    K1: float = param(default=20.0, unit="1/s^2", constraint="positive")
    K2: float = param(default=20.0, unit="1/s", constraint="positive")
    K3: float = param(default=0.6, unit="1/s^2", constraint="nonnegative")
    K4: float = param(default=1.9, unit="1/s", constraint="nonnegative")
    reference: object | None = None
    feedforward: bool = static_field(default=True)
    saturation: Saturation | None = None
    guard_angle: float = param(default=1.3962634015954636, unit="rad", constraint="positive")

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        r, r_dot, r_ddot = _reference(self.reference, t)
        if not self.feedforward:
            r_dot, r_ddot = 0.0, 0.0
        f0, _, g = _pendulum_terms(self.model, x, self.guard_angle)
        theta_c = r - (self.K3 * x[X] + self.K4 * x[X_DOT]) / self.model.g
        v = r_ddot - self.K1 * (x[THETA] - theta_c) - self.K2 * (x[THETA_DOT] - r_dot)
        u = jnp.reshape((v - f0[THETA_DOT]) / g, (1,))
        return u if self.saturation is None else self.saturation(u)
