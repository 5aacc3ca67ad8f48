"""The double inverted pendulum on a cart: two links in series on a pin joint each."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .._pytree import param, pytree_dataclass, static_field
from ..fastmath import sincos
from .base import Plant, _scalar_input, mechanical_linearization

__all__ = ["DoublePendulumCart", "X", "THETA1", "THETA2", "X_DOT", "THETA1_DOT", "THETA2_DOT"]

#: Named state indices of :class:`DoublePendulumCart`: ``(x, θ1, θ2, ẋ, θ̇1, θ̇2)``.
X, THETA1, THETA2, X_DOT, THETA1_DOT, THETA2_DOT = range(6)

_LINKS = ("rods", "points")


@pytree_dataclass
class DoublePendulumCart(Plant):
    r"""Two links on a cart, each angle measured from the upward vertical (θ = 0 upright).

    Link 1 hangs on the cart's pivot, link 2 on the tip of link 1. With
    ``q = (x, θ1, θ2)`` the Euler–Lagrange equations are ``D(q) q̈ = r(q, q̇) + (F, 0, 0)``::

        D = [[M + m1 + m2,  a1 cos θ1,             a2 cos θ2           ],
             [a1 cos θ1,    b1,                    b12 cos(θ1 - θ2)    ],
             [a2 cos θ2,    b12 cos(θ1 - θ2),      b2                  ]]
        r = (a1 sin θ1 θ̇1² + a2 sin θ2 θ̇2² - f_c ẋ,
             a1 g sin θ1 - b12 sin(θ1 - θ2) θ̇2² - f1 θ̇1 + f2 (θ̇2 - θ̇1),
             a2 g sin θ2 + b12 sin(θ1 - θ2) θ̇1² - f2 (θ̇2 - θ̇1))

    with ``a1 = m1 c1 + m2 l1``, ``a2 = m2 c2``, ``b1 = m1 c1² + m2 l1² + J1``,
    ``b2 = m2 c2² + J2``, ``b12 = m2 l1 c2``, where ``c_i`` is the distance
    from a link's joint to its centre of mass and ``J_i`` its inertia about
    the centre of mass. ``links`` (static) says which: ``"rods"`` (uniform
    rods, ``c = l/2``, ``J = m l²/12``) or ``"points"`` (point masses at the
    link ends, ``c = l``, ``J = 0``). These are computed from the masses and
    lengths, never stored, so perturbing ``m1`` or ``l1`` changes all of them.

    ``f1`` is viscous friction in the cart's pivot (on ``θ̇1``), ``f2`` in the
    joint between the links (on the relative rate ``θ̇2 - θ̇1``), ``f_c`` on
    the cart. ``F = u + d``: the input is the cart force in N, and so is the
    disturbance.

    The 3×3 system is solved in closed form (the adjugate of the symmetric
    D), so the dynamics are elementwise and batch in the component layout.

    State ``(x, θ1, θ2, ẋ, θ̇1, θ̇2)`` in (m, rad, rad, m/s, rad/s, rad/s);
    named indices :data:`X`, :data:`THETA1`, ... .
    """

    M: float = param(unit="kg", constraint="positive", doc="cart mass")
    m1: float = param(unit="kg", constraint="positive", doc="mass of link 1")
    m2: float = param(unit="kg", constraint="positive", doc="mass of link 2")
    l1: float = param(unit="m", constraint="positive", doc="length of link 1 (pivot to joint)")
    l2: float = param(unit="m", constraint="positive", doc="length of link 2")
    f_c: float = param(default=0.0, unit="N s/m", constraint="nonnegative", doc="cart viscous friction")
    f1: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="pivot friction (link 1 to cart)")
    f2: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="joint friction (link 2 to link 1)")
    g: float = param(default=9.81, unit="m/s^2", constraint="positive", doc="gravity")
    links: str = static_field(default="rods")

    state_names: ClassVar[tuple[str, ...]] = ("x", "theta1", "theta2", "x_dot", "theta1_dot", "theta2_dot")
    input_dim: ClassVar[int] = 1
    elementwise: ClassVar[bool] = True
    angle_indices: ClassVar[tuple[int, ...]] = (THETA1, THETA2)
    #: The input's name and unit, for figures.
    input_label: ClassVar[str] = "F [N]"

    def __post_init__(self):
        if self.links not in _LINKS:
            raise ValueError(f"DoublePendulumCart.links must be one of {_LINKS}, got {self.links!r}")

    # Link geometry, derived from the masses and lengths.
    @property
    def c1(self) -> float | jax.Array:
        """Joint-to-centre-of-mass distance of link 1, m."""
        return self.l1 / 2 if self.links == "rods" else self.l1

    @property
    def c2(self) -> float | jax.Array:
        """Joint-to-centre-of-mass distance of link 2, m."""
        return self.l2 / 2 if self.links == "rods" else self.l2

    @property
    def J1(self) -> float | jax.Array:
        """Inertia of link 1 about its centre of mass, kg m²."""
        return self.m1 * self.l1**2 / 12 if self.links == "rods" else 0.0 * self.m1

    @property
    def J2(self) -> float | jax.Array:
        """Inertia of link 2 about its centre of mass, kg m²."""
        return self.m2 * self.l2**2 / 12 if self.links == "rods" else 0.0 * self.m2

    @property
    def total_mass(self) -> float | jax.Array:
        """``M + m1 + m2`` in kg."""
        return self.M + self.m1 + self.m2

    def _coefficients(self):
        a1 = self.m1 * self.c1 + self.m2 * self.l1
        a2 = self.m2 * self.c2
        b1 = self.m1 * self.c1**2 + self.m2 * self.l1**2 + self.J1
        b2 = self.m2 * self.c2**2 + self.J2
        b12 = self.m2 * self.l1 * self.c2
        return a1, a2, b1, b2, b12

    def mass_matrix(self, x: jax.Array) -> jax.Array:
        """``D(q)``, shape (3, 3) (or (3, 3, B) for component states)."""
        s1, c1 = sincos(x[THETA1])
        s2, c2 = sincos(x[THETA2])
        a1, a2, b1, b2, b12 = self._coefficients()
        c12 = c1 * c2 + s1 * s2
        one = jnp.ones_like(c1)
        return jnp.stack(
            [
                jnp.stack([self.total_mass * one, a1 * c1, a2 * c2]),
                jnp.stack([a1 * c1, b1 * one, b12 * c12]),
                jnp.stack([a2 * c2, b12 * c12, b2 * one]),
            ]
        )

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """``ẋ`` for state ``x`` (6,), input ``u`` (1,) or () (cart force, N), cart force disturbance ``d`` (N)."""
        th1_dot, th2_dot, x_dot = x[THETA1_DOT], x[THETA2_DOT], x[X_DOT]
        s1, c1 = sincos(x[THETA1])
        s2, c2 = sincos(x[THETA2])
        s12, c12 = s1 * c2 - c1 * s2, c1 * c2 + s1 * s2  # sin, cos of θ1 - θ2
        a1, a2, b1, b2, b12 = self._coefficients()
        rel = th2_dot - th1_dot
        r0 = _scalar_input(u) + disturbance + a1 * s1 * th1_dot**2 + a2 * s2 * th2_dot**2 - self.f_c * x_dot
        r1 = a1 * self.g * s1 - b12 * s12 * th2_dot**2 - self.f1 * th1_dot + self.f2 * rel
        r2 = a2 * self.g * s2 + b12 * s12 * th1_dot**2 - self.f2 * rel
        # D = [[a, b, c], [b, d, e], [c, e, f]]; q̈ = adj(D) r / det(D).
        a, b, c, d, e, f = self.total_mass, a1 * c1, a2 * c2, b1, b12 * c12, b2
        A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
        A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * A11 + b * A12 + c * A13
        x_ddot = (A11 * r0 + A12 * r1 + A13 * r2) / det
        th1_ddot = (A12 * r0 + A22 * r1 + A23 * r2) / det
        th2_ddot = (A13 * r0 + A23 * r1 + A33 * r2) / det
        return jnp.stack([x_dot, th1_dot, th2_dot, x_ddot, th1_ddot, th2_ddot])

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` at rest upright with zero input, in closed form (numpy; concrete scalar parameters).

        ``D₀ q̈ = K q + C q̇ + e u`` with ``D₀`` the mass matrix at upright,
        ``K = diag(0, a1 g, a2 g)``, the friction matrix ``C`` and ``e = (1, 0, 0)``.
        """
        a1, a2, b1, b2, b12 = (float(v) for v in self._coefficients())
        Mt, g, f_c, f1, f2 = (float(v) for v in (self.total_mass, self.g, self.f_c, self.f1, self.f2))
        D = [[Mt, a1, a2], [a1, b1, b12], [a2, b12, b2]]
        C = [[-f_c, 0.0, 0.0], [0.0, -(f1 + f2), f2], [0.0, f2, -f2]]
        return mechanical_linearization(D, np.diag([0.0, a1 * g, a2 * g]), C, [1.0, 0.0, 0.0])

    def energy(self, x: jax.Array) -> jax.Array:
        """Total mechanical energy in J, zero at rest upright: ``½ q̇ᵀ D(q) q̇ + a1 g (cos θ1 - 1) + a2 g (cos θ2 - 1)``."""
        s1, c1 = sincos(x[THETA1])
        s2, c2 = sincos(x[THETA2])
        a1, a2, b1, b2, b12 = self._coefficients()
        xd, w1, w2 = x[X_DOT], x[THETA1_DOT], x[THETA2_DOT]
        kinetic = (
            0.5 * self.total_mass * xd**2
            + 0.5 * b1 * w1**2
            + 0.5 * b2 * w2**2
            + a1 * c1 * xd * w1
            + a2 * c2 * xd * w2
            + b12 * (c1 * c2 + s1 * s2) * w1 * w2
        )
        return kinetic + a1 * self.g * (c1 - 1.0) + a2 * self.g * (c2 - 1.0)

    def sketch(self, x: npt.ArrayLike) -> dict:
        """Geometry for drawing state ``x``: cart, joint and tip (to scale)."""
        import numpy as np

        x = np.asarray(x, dtype=float)
        l1, l2 = float(self.l1), float(self.l2)
        joint = (x[X] + l1 * np.sin(x[THETA1]), l1 * np.cos(x[THETA1]))
        tip = (joint[0] + l2 * np.sin(x[THETA2]), joint[1] + l2 * np.cos(x[THETA2]))
        return {
            "points": np.array([[x[X], 0.0], joint, tip]),
            "cart": x[X],
            "wheel": None,
            "length": l1 + l2,
            "to_scale": True,
        }
