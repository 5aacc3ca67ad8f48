"""The general cart-pole: cart on a rail, pendulum on a pin joint."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .._pytree import param, pytree_dataclass
from ..fastmath import sincos
from .base import Plant, _scalar_input, mechanical_linearization

__all__ = ["CartPole", "X", "THETA", "X_DOT", "THETA_DOT"]

#: Named state indices of :class:`CartPole`: ``(x, θ, ẋ, θ̇)``.
X, THETA, X_DOT, THETA_DOT = 0, 1, 2, 3


@pytree_dataclass
class CartPole(Plant):
    r"""Cart-pole with pendulum inertia, viscous friction and a motor stage.

    Equations of motion (θ = 0 upright, θ positive in the direction of +x at
    the pendulum's top, so the centre of mass is at ``(x + l sin θ, l cos θ)``)::

        (M + m) ẍ + m l cos θ θ̈ - m l sin θ θ̇² + f_c ẋ = F
        J_p θ̈ - m g l sin θ + m l cos θ ẍ + f_p θ̇ = 0

    with ``J_p = J + m l²`` the inertia about the pivot and the cart force
    ``F = force_per_input · u + force_per_velocity · ẋ + d``. With the default
    ``force_per_input = 1`` and ``force_per_velocity = 0`` the input is the
    force in N; the 003 lab rig's DC motor ``F = p1 u + p2 ẋ`` is
    ``force_per_input = p1``, ``force_per_velocity = p2`` and the input is the
    motor command. The disturbance ``d`` is an external force on the cart in N
    (it does not pass through the motor).

    State ``(x, θ, ẋ, θ̇)`` in (m, rad, m/s, rad/s); named indices
    :data:`X`, :data:`THETA`, :data:`X_DOT`, :data:`THETA_DOT`.
    """

    M: float = param(unit="kg", constraint="positive", doc="cart mass")
    m: float = param(unit="kg", constraint="positive", doc="pendulum mass")
    l: float = param(unit="m", constraint="positive", doc="pivot to pendulum centre of mass")
    J: float = param(
        default=0.0, unit="kg m^2", constraint="nonnegative", doc="pendulum inertia about its centre of mass"
    )
    f_c: float = param(default=0.0, unit="N s/m", constraint="nonnegative", doc="cart viscous friction")
    f_p: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="pivot viscous friction")
    g: float = param(default=9.81, unit="m/s^2", constraint="positive", doc="gravity")
    force_per_input: float = param(default=1.0, unit="N per unit input", constraint="nonzero", doc="motor gain p1")
    force_per_velocity: float = param(default=0.0, unit="N s/m", constraint="nonpositive", doc="motor back-EMF term p2")

    state_names: ClassVar[tuple[str, ...]] = ("x", "theta", "x_dot", "theta_dot")
    input_dim: ClassVar[int] = 1
    elementwise: ClassVar[bool] = True
    angle_indices: ClassVar[tuple[int, ...]] = (THETA,)

    @property
    def input_label(self) -> str:
        """The input's name and unit, for figures: the force, or the motor command of a motor stage."""
        try:
            force = float(self.force_per_input) == 1.0 and float(self.force_per_velocity) == 0.0
        except TypeError:  # batched or traced parameters
            force = False
        return "F [N]" if force else "u (motor command)"

    @property
    def total_mass(self) -> float | jax.Array:
        """``M + m`` in kg."""
        return self.M + self.m

    @property
    def pivot_inertia(self) -> float | jax.Array:
        """``J_p = J + m l²`` in kg m², the pendulum inertia about the pivot."""
        return self.J + self.m * self.l**2

    def cart_force(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """Force on the cart in N: ``p1 u + p2 ẋ + d``."""
        return self.force_per_input * _scalar_input(u) + self.force_per_velocity * x[X_DOT] + disturbance

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """``ẋ`` for state ``x`` (4,), input ``u`` (1,) or (), cart force disturbance ``d`` (N)."""
        theta, x_dot, theta_dot = x[THETA], x[X_DOT], x[THETA_DOT]
        s, c = sincos(theta)
        ml = self.m * self.l
        J_p = self.pivot_inertia
        m_tot = self.total_mass
        r_cart = self.cart_force(x, u, disturbance) + ml * s * theta_dot**2 - self.f_c * x_dot
        r_pend = ml * self.g * s - self.f_p * theta_dot
        det = m_tot * J_p - (ml * c) ** 2
        x_ddot = (J_p * r_cart - ml * c * r_pend) / det
        theta_ddot = (m_tot * r_pend - ml * c * r_cart) / det
        return jnp.stack([x_dot, theta_dot, x_ddot, theta_ddot])

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` at rest upright with zero input, in closed form (numpy; concrete scalar parameters).

        ``D q̈ = K q + C q̇ + e u`` with ``D = [[M + m, m l], [m l, J_p]]``,
        ``K = diag(0, m g l)``, ``C = diag(p2 - f_c, -f_p)``, ``e = (p1, 0)``;
        equal to :func:`pendjax.linearize` without tracing.
        """
        M, m, l, J, f_c, f_p, g, p1, p2 = (
            float(getattr(self, k))
            for k in ("M", "m", "l", "J", "f_c", "f_p", "g", "force_per_input", "force_per_velocity")
        )
        ml = m * l
        return mechanical_linearization(
            [[M + m, ml], [ml, J + m * l * l]], [[0.0, 0.0], [0.0, ml * g]], [[p2 - f_c, 0.0], [0.0, -f_p]], [p1, 0.0]
        )

    def energy(self, x: jax.Array) -> jax.Array:
        """Total mechanical energy in J, zero at rest upright.

        ``½(M+m)ẋ² + m l cos θ ẋ θ̇ + ½ J_p θ̇² + m g l (cos θ - 1)``. Without
        friction and input it is conserved; friction and the motor's back-EMF
        only remove it.
        """
        theta, x_dot, theta_dot = x[THETA], x[X_DOT], x[THETA_DOT]
        ml = self.m * self.l
        kinetic = (
            0.5 * self.total_mass * x_dot**2
            + ml * sincos(theta)[1] * x_dot * theta_dot
            + 0.5 * self.pivot_inertia * theta_dot**2
        )
        return kinetic + ml * self.g * (sincos(theta)[1] - 1.0)

    def pendulum_energy(self, x: jax.Array) -> jax.Array:
        """Energy of the pendulum alone, ``½ J_p θ̇² + m g l (cos θ - 1)`` in J.

        This is the quantity the 003 swing-up laws regulate to ``E0 = 0``; it is
        ``-2 m g l`` hanging at rest.
        """
        theta, theta_dot = x[THETA], x[THETA_DOT]
        return 0.5 * self.pivot_inertia * theta_dot**2 + self.m * self.g * self.l * (sincos(theta)[1] - 1.0)

    def sketch(self, x: npt.ArrayLike) -> dict:
        """Geometry for drawing state ``x`` (one state, numpy): see :func:`pendjax.animation.animate`.

        The rod is drawn from the pivot to twice the centre-of-mass distance
        (a uniform rod's length; a point mass then sits at its middle).
        """
        import numpy as np

        x = np.asarray(x, dtype=float)
        rod = 2.0 * float(self.l)
        c, th = x[X], x[THETA]
        return {
            "points": np.array([[c, 0.0], [c + rod * np.sin(th), rod * np.cos(th)]]),
            "cart": c,
            "wheel": None,
            "length": rod,
            "to_scale": True,
        }
