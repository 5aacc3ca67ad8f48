"""The rotary (Furuta) pendulum: a motor-driven horizontal arm with a pendulum at its tip."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .._pytree import param, pytree_dataclass
from ..fastmath import sincos
from .base import Plant, _scalar_input, mechanical_linearization

__all__ = ["FurutaPendulum", "ARM", "ALPHA", "ARM_DOT", "ALPHA_DOT"]

#: Named state indices of :class:`FurutaPendulum`: ``(θ, α, θ̇, α̇)``.
ARM, ALPHA, ARM_DOT, ALPHA_DOT = 0, 1, 2, 3


@pytree_dataclass
class FurutaPendulum(Plant):
    r"""Rotary inverted pendulum driven by a DC motor (the Quanser QUBE-Servo 2 and rigs like it).

    A uniform arm of mass ``mr`` and length ``Lr`` turns in the horizontal
    plane about a vertical motor shaft (arm angle ``θ``, positive
    counter-clockwise seen from above). At its tip a uniform rod of mass
    ``mp`` and length ``Lp`` swings on a pin whose axis is the arm, so the
    pendulum moves in the vertical plane perpendicular to the arm (angle
    ``α``, 0 upright). **Sign convention:** ``α`` is positive when the
    pendulum's top leans in the direction of increasing ``θ`` (the arm tip's
    direction of travel), just as a cart-pole's ``θ`` is positive towards
    ``+x``. With ``r̂ = (cos θ, sin θ, 0)`` along the arm and
    ``t̂ = (-sin θ, cos θ, 0)``, the pendulum's centre of mass is at
    ``Lr r̂ + lp (sin α t̂ + cos α ẑ)``.

    The Lagrangian of the two rods (the pendulum's inertia about its centre,
    ``mp Lp²/12``, taken about the axes perpendicular to the rod; the angular
    velocity ``θ̇ ẑ - α̇ r̂`` has the component ``θ̇ sin α`` perpendicular to
    the rod besides ``α̇``) gives, with ``s = sin α``, ``c = cos α``::

        (Jr + mp Lr² + Jp s²) θ̈ + mp Lr lp c α̈ + 2 Jp s c θ̇ α̇ - mp Lr lp s α̇² = τ - Dr θ̇
        mp Lr lp c θ̈ + Jp α̈ - Jp s c θ̇² - mp g lp s = -Dp α̇ + d
        τ = kt (V - km θ̇) / Rm

    where ``lp = Lp/2`` is the pivot-to-centre-of-mass distance,
    ``Jp = mp Lp²/3`` the pendulum's inertia about its pivot and
    ``Jr = mr Lr²/3`` the arm's about the motor shaft (a rod pivoted at one
    end; the motor's own rotor inertia is not modelled). These are computed
    from the fields, never stored. Quanser's workbook writes the same
    equations with its own positive direction of ``α`` (the coupling terms
    change sign) and drops the pendulum's centre inertia from the ``sin² α``
    term; here it is kept, as the rigid-body kinetic energy has it.

    The input is the motor voltage ``V`` in volts; the QUBE-Servo 2's
    amplifier limits it to ±10 V, a limit that belongs to the controller's
    saturation (as for every pendjax plant, none is stored here). The
    back-EMF term ``-kt km θ̇ / Rm`` damps the arm. The disturbance ``d`` is
    an external torque in N m on the pendulum about its joint (the arm's
    axis), positive in the direction of ``α``.

    State ``(θ, α, θ̇, α̇)`` in (rad, rad, rad/s, rad/s); named indices
    :data:`ARM`, :data:`ALPHA`, :data:`ARM_DOT`, :data:`ALPHA_DOT`. Only the
    pendulum angle ``α`` is judged for "upright" (``angle_indices = (1,)``);
    the arm angle ``θ`` is a revolute coordinate too (the arm may turn any
    number of times), but it has no upright and the dynamics do not depend
    on it.
    """

    Rm: float = param(unit="ohm", constraint="positive", doc="motor terminal resistance")
    kt: float = param(unit="N m/A", constraint="positive", doc="motor torque constant")
    km: float = param(unit="V s/rad", constraint="nonnegative", doc="motor back-EMF constant")
    mr: float = param(unit="kg", constraint="positive", doc="arm mass")
    Lr: float = param(unit="m", constraint="positive", doc="arm length, motor shaft to pendulum pivot")
    mp: float = param(unit="kg", constraint="positive", doc="pendulum mass")
    Lp: float = param(unit="m", constraint="positive", doc="pendulum length (uniform rod)")
    Dr: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="arm viscous damping")
    Dp: float = param(default=0.0, unit="N m s/rad", constraint="nonnegative", doc="pendulum joint viscous damping")
    g: float = param(default=9.81, unit="m/s^2", constraint="positive", doc="gravity")

    state_names: ClassVar[tuple[str, ...]] = ("theta", "alpha", "theta_dot", "alpha_dot")
    input_dim: ClassVar[int] = 1
    elementwise: ClassVar[bool] = True
    angle_indices: ClassVar[tuple[int, ...]] = (ALPHA,)
    #: The input's name and unit, for figures.
    input_label: ClassVar[str] = "V [V]"

    # Derived geometry, from the fields.
    @property
    def arm_inertia(self) -> float | jax.Array:
        """``Jr = mr Lr²/3`` in kg m², the arm's inertia about the motor shaft."""
        return self.mr * self.Lr**2 / 3.0

    @property
    def pendulum_com(self) -> float | jax.Array:
        """``lp = Lp/2`` in m, the pendulum's pivot-to-centre-of-mass distance."""
        return self.Lp / 2.0

    @property
    def pendulum_inertia(self) -> float | jax.Array:
        """``Jp = mp Lp²/3`` in kg m², the pendulum's inertia about its pivot (``mp Lp²/12 + mp lp²``)."""
        return self.mp * self.Lp**2 / 3.0

    def motor_torque(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """Motor torque on the arm in N m: ``kt (V - km θ̇) / Rm``."""
        return self.kt * (_scalar_input(u) - self.km * x[ARM_DOT]) / self.Rm

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """``ẋ`` for state ``x`` (4,), input ``u`` (1,) or () (motor voltage, V), pendulum torque ``d`` (N m).

        Returns
        -------
        array, shape (4,)
            ``(θ̇, α̇, θ̈, α̈)`` in (rad/s, rad/s, rad/s², rad/s²).
        """
        th_dot, al_dot = x[ARM_DOT], x[ALPHA_DOT]
        s, c = sincos(x[ALPHA])
        lp, Jp = self.pendulum_com, self.pendulum_inertia
        mLl = self.mp * self.Lr * lp
        d11 = self.arm_inertia + self.mp * self.Lr**2 + Jp * s * s
        d12 = mLl * c
        r1 = self.motor_torque(x, u) - self.Dr * th_dot - 2.0 * Jp * s * c * th_dot * al_dot + mLl * s * al_dot**2
        r2 = Jp * s * c * th_dot**2 + self.mp * self.g * lp * s - self.Dp * al_dot + disturbance
        det = d11 * Jp - d12 * d12
        th_ddot = (Jp * r1 - d12 * r2) / det
        al_ddot = (d11 * r2 - d12 * r1) / det
        return jnp.stack([th_dot, al_dot, th_ddot, al_ddot])

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` at rest upright with zero input, in closed form (numpy; concrete scalar parameters).

        ``D q̈ = K q + C q̇ + e V`` with ``D = [[Jr + mp Lr², mp Lr lp], [mp Lr lp, Jp]]``,
        ``K = diag(0, mp g lp)``, ``C = diag(-Dr - kt km/Rm, -Dp)``, ``e = (kt/Rm, 0)``;
        equal to :func:`pendjax.linearize` without tracing.
        """
        Rm, kt, km, mr, Lr, mp, Lp, Dr, Dp, g = (
            float(getattr(self, k)) for k in ("Rm", "kt", "km", "mr", "Lr", "mp", "Lp", "Dr", "Dp", "g")
        )
        lp, Jp, Jr = Lp / 2.0, mp * Lp**2 / 3.0, mr * Lr**2 / 3.0
        mLl = mp * Lr * lp
        return mechanical_linearization(
            [[Jr + mp * Lr**2, mLl], [mLl, Jp]],
            [[0.0, 0.0], [0.0, mp * g * lp]],
            [[-Dr - kt * km / Rm, 0.0], [0.0, -Dp]],
            [kt / Rm, 0.0],
        )

    def energy(self, x: jax.Array) -> jax.Array:
        """Total mechanical energy in J, zero at rest upright.

        ``½ (Jr + mp Lr² + Jp sin² α) θ̇² + mp Lr lp cos α θ̇ α̇ + ½ Jp α̇² + mp g lp (cos α - 1)``;
        ``-2 mp g lp`` hanging at rest. Without damping, back-EMF and input it
        is conserved.
        """
        th_dot, al_dot = x[ARM_DOT], x[ALPHA_DOT]
        s, c = sincos(x[ALPHA])
        lp, Jp = self.pendulum_com, self.pendulum_inertia
        kinetic = (
            0.5 * (self.arm_inertia + self.mp * self.Lr**2 + Jp * s * s) * th_dot**2
            + self.mp * self.Lr * lp * c * th_dot * al_dot
            + 0.5 * Jp * al_dot**2
        )
        return kinetic + self.mp * self.g * lp * (c - 1.0)

    def sketch(self, x: npt.ArrayLike) -> dict:
        """Geometry for drawing state ``x`` (one state, numpy): see :func:`pendjax.animation.animate`.

        The arm is drawn unrolled: its tip's arc length ``Lr θ`` is the
        "cart", and the pendulum is seen in its own swing plane, to scale.
        """
        import numpy as np

        x = np.asarray(x, dtype=float)
        Lr, Lp = float(self.Lr), float(self.Lp)
        tip, al = Lr * x[ARM], x[ALPHA]
        return {
            "points": np.array([[tip, 0.0], [tip + Lp * np.sin(al), Lp * np.cos(al)]]),
            "cart": tip,
            "wheel": None,
            "length": Lp,
            "to_scale": True,
        }
