"""The reaction-wheel pendulum of the 004 document."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .. import fastmath
from .._pytree import param, pytree_dataclass, static_field
from ..fastmath import sincos
from .base import Plant, _scalar_input

__all__ = ["ReactionWheel", "THETA_P", "THETA_R", "THETA_P_DOT", "THETA_R_DOT"]

#: Named state indices of :class:`ReactionWheel`: ``(θ_p, θ_r, θ̇_p, θ̇_r)``.
THETA_P, THETA_R, THETA_P_DOT, THETA_R_DOT = 0, 1, 2, 3


@pytree_dataclass
class ReactionWheel(Plant):
    r"""Pendulum balanced by a motor-driven wheel at its tip.

    With ``θ_p`` the pendulum angle (0 upright) and ``θ_r`` the wheel's
    absolute angle, the motor torque ``τ`` acts between pendulum and wheel::

        J_p θ̈_p = m g l sin θ_p - τ + d
        J_r θ̈_r = τ
        τ = k_m u - b_v ω - τ_c sign(ω),   ω = θ̇_r - θ̇_p

    so that, without friction, the linearisation about upright is the
    document's ``θ̈_p = a θ_p + b_p u``, ``θ̈_r = b_r u`` with
    ``a = m g l / J_p``, ``b_p = -k_m / J_p``, ``b_r = k_m / J_r``.

    The document's wheel equation has no gravity term, which holds when
    ``θ_r`` is the wheel's absolute angle; friction acts in the bearing, on the
    relative speed ``ω`` (the document identifies it with the pendulum locked,
    where the two coincide). The document reports Coulomb friction with a
    negative sign; physically it opposes the motion, and so it does here.

    ``d`` is an external torque on the pendulum in the same units as
    ``k_m u``. ``coulomb_sharpness`` (static) selects the Coulomb term:
    ``None`` the hard ``sign(ω)``, a number ``k`` the smooth ``tanh(k ω)``.

    State ``(θ_p, θ_r, θ̇_p, θ̇_r)`` in (rad, rad, rad/s, rad/s).
    """

    J_p: float = param(unit="kg m^2", constraint="positive", doc="pendulum and wheel inertia about the pivot")
    J_r: float = param(unit="kg m^2", constraint="positive", doc="wheel inertia about its axle")
    m: float = param(unit="kg", constraint="positive", doc="total mass")
    l: float = param(unit="m", constraint="positive", doc="pivot to centre of mass")
    motor_gain: float = param(
        default=1.0, unit="N m per unit input", constraint="nonzero", doc="motor torque per unit command"
    )
    viscous: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="bearing viscous friction")
    coulomb: float = param(default=0.0, unit="N m", constraint="nonnegative", doc="bearing Coulomb friction")
    g: float = param(default=9.81, unit="m/s^2", constraint="positive", doc="gravity")
    coulomb_sharpness: float | None = static_field(default=None)

    state_names: ClassVar[tuple[str, ...]] = ("theta_p", "theta_r", "theta_p_dot", "theta_r_dot")
    input_dim: ClassVar[int] = 1
    elementwise: ClassVar[bool] = True
    angle_indices: ClassVar[tuple[int, ...]] = (THETA_P,)

    #: The input's name and unit, for figures.
    input_label: ClassVar[str] = "u (motor command)"

    @property
    def a(self) -> float | jax.Array:
        """``m g l / J_p`` in 1/s², the document's ``a = ω²``."""
        return self.m * self.g * self.l / self.J_p

    @property
    def b_p(self) -> float | jax.Array:
        """``-k_m / J_p``: pendulum acceleration per unit input."""
        return -self.motor_gain / self.J_p

    @property
    def b_r(self) -> float | jax.Array:
        """``k_m / J_r``: wheel acceleration per unit input."""
        return self.motor_gain / self.J_r

    def bearing_torque(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """Net torque from the motor on the wheel, ``k_m u`` minus bearing friction."""
        omega = x[THETA_R_DOT] - x[THETA_P_DOT]
        if self.coulomb_sharpness is None:
            coulomb = jnp.sign(omega)
        else:
            # float(): a static np.float64 would promote a float32 rollout to float64 (a Python float is weak).
            coulomb = fastmath.tanh(float(self.coulomb_sharpness) * omega)
        return self.motor_gain * _scalar_input(u) - self.viscous * omega - self.coulomb * coulomb

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """``ẋ`` for state ``x`` (4,), input ``u`` (1,) or (), pendulum torque disturbance ``d``."""
        tau = self.bearing_torque(x, u)
        gravity = self.m * self.g * self.l * sincos(x[THETA_P])[0]
        theta_p_ddot = (gravity - tau + disturbance) / self.J_p
        theta_r_ddot = tau / self.J_r
        return jnp.stack([x[THETA_P_DOT], x[THETA_R_DOT], theta_p_ddot, theta_r_ddot])

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` at rest upright with zero input, in closed form (numpy; concrete scalar parameters).

        The bearing's viscous friction acts on the relative speed; the hard
        Coulomb term has no slope at rest (as ``jax.jacfwd`` of ``sign``), the
        smooth one adds ``coulomb · coulomb_sharpness`` to it.
        """
        import numpy as np

        J_p, J_r, m, l, k, b, c, g = (
            float(getattr(self, f)) for f in ("J_p", "J_r", "m", "l", "motor_gain", "viscous", "coulomb", "g")
        )
        if self.coulomb_sharpness is not None:
            b += c * float(self.coulomb_sharpness)
        A = np.zeros((4, 4))
        A[THETA_P, THETA_P_DOT] = A[THETA_R, THETA_R_DOT] = 1.0
        A[THETA_P_DOT, THETA_P] = m * g * l / J_p
        A[THETA_P_DOT, [THETA_P_DOT, THETA_R_DOT]] = -b / J_p, b / J_p
        A[THETA_R_DOT, [THETA_P_DOT, THETA_R_DOT]] = b / J_r, -b / J_r
        B = np.zeros((4, 1))
        B[THETA_P_DOT, 0], B[THETA_R_DOT, 0] = -k / J_p, k / J_r
        return A, B

    def energy(self, x: jax.Array) -> jax.Array:
        """``½ J_p θ̇_p² + ½ J_r θ̇_r² + m g l (cos θ_p - 1)``, zero at rest upright."""
        return (
            0.5 * self.J_p * x[THETA_P_DOT] ** 2
            + 0.5 * self.J_r * x[THETA_R_DOT] ** 2
            + self.m * self.g * self.l * (sincos(x[THETA_P])[1] - 1.0)
        )

    def pendulum_energy(self, x: jax.Array) -> jax.Array:
        """``½ J_p θ̇_p² + m g l (cos θ_p - 1)``: the pendulum's share of :meth:`energy`."""
        return 0.5 * self.J_p * x[THETA_P_DOT] ** 2 + self.m * self.g * self.l * (sincos(x[THETA_P])[1] - 1.0)

    def sketch(self, x: npt.ArrayLike) -> dict:
        """Geometry for drawing state ``x``: 004 fixes only ``m l``, not ``l``, so the rod has unit length."""
        import numpy as np

        x = np.asarray(x, dtype=float)
        th = x[THETA_P]
        return {
            "points": np.array([[0.0, 0.0], [np.sin(th), np.cos(th)]]),
            "cart": None,
            "wheel": x[THETA_R],
            "length": 1.0,
            "to_scale": False,
        }
