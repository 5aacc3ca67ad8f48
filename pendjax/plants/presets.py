"""The plants of the source documents, and their documents' state frames.

Each document writes its state in its own order and sign; pendjax uses
``(q, q̇)`` with ``θ = 0`` upright everywhere. A :class:`DocumentFrame` maps
between the two so that the documents' matrices and gains can be compared
with ours after the documented permutation and sign change.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from .base import Plant
from .cartpole import CartPole
from .double_pendulum import DoublePendulumCart
from .furuta import FurutaPendulum
from .reaction_wheel import ReactionWheel

__all__ = [
    "DocumentFrame",
    "FRAME_000",
    "FRAME_002",
    "FRAME_003",
    "FRAME_004",
    "cartpole_000",
    "cartpole_002",
    "cartpole_003",
    "reaction_wheel_004",
    "double_pendulum_cart",
    "qube_servo2",
    "PRESETS",
    "preset",
]


@dataclasses.dataclass(frozen=True)
class DocumentFrame:
    """Linear change of state coordinates ``x_doc = T x``.

    ``x_doc[i] = signs[i] * x[order[i]]``. The input is the same in both
    frames for all four documents.

    Parameters
    ----------
    order : tuple of int
        Which of our states each document state is.
    signs : tuple of float
        ±1 per document state.
    names : tuple of str
        The document's state names, for tables.
    """

    order: tuple[int, ...]
    signs: tuple[float, ...]
    names: tuple[str, ...]

    @property
    def T(self) -> np.ndarray:
        """The (n, n) matrix with ``x_doc = T x``."""
        n = len(self.order)
        T = np.zeros((n, n))
        T[np.arange(n), self.order] = self.signs
        return T

    def state_to_doc(self, x: npt.ArrayLike) -> np.ndarray:
        """``x_doc = T x`` for x of shape (..., n)."""
        return np.asarray(x) @ self.T.T

    def state_from_doc(self, x_doc: npt.ArrayLike) -> np.ndarray:
        """``x = T⁻¹ x_doc`` (T is orthogonal, so ``T⁻¹ = Tᵀ``)."""
        return np.asarray(x_doc) @ self.T

    def system_to_doc(self, A: npt.ArrayLike, B: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(T A Tᵀ, T B)``: our linear model in the document's coordinates."""
        T = self.T
        return T @ np.asarray(A) @ T.T, T @ np.asarray(B)

    def gain_to_doc(self, K: npt.ArrayLike) -> np.ndarray:
        """``K Tᵀ``: a gain for ``u = -K x`` written for ``u = -K_doc x_doc``."""
        return np.asarray(K) @ self.T.T

    def gain_from_doc(self, K_doc: npt.ArrayLike) -> np.ndarray:
        """``K_doc T``: the document's gain in our coordinates."""
        return np.asarray(K_doc) @ self.T


#: 000 writes ``(x, θ, ẋ, θ̇)`` with θ of the opposite sign (its mass matrix has
#: ``-½ m1 l1 cos θ`` off the diagonal where ours has ``+m l cos θ``).
FRAME_000 = DocumentFrame(order=(0, 1, 2, 3), signs=(1, -1, 1, -1), names=("x", "theta", "x_dot", "theta_dot"))
#: 002 writes ``(θ, θ̇, x, ẋ)`` with our sign of θ.
FRAME_002 = DocumentFrame(order=(1, 3, 0, 2), signs=(1, 1, 1, 1), names=("theta", "theta_dot", "x", "x_dot"))
#: 003's equations (1)-(2) are ours; it lists ``(x, ẋ, θ, θ̇)``.
FRAME_003 = DocumentFrame(order=(0, 2, 1, 3), signs=(1, 1, 1, 1), names=("x", "x_dot", "theta", "theta_dot"))
#: 004 writes ``(δθ_p, θ̇_p, θ_r, θ̇_r)`` with upright at ``θ_p = π``; ``δθ_p`` is our θ_p.
FRAME_004 = DocumentFrame(
    order=(0, 2, 1, 3), signs=(1, 1, 1, 1), names=("dtheta_p", "theta_p_dot", "theta_r", "theta_r_dot")
)


def cartpole_000() -> CartPole:
    """000: cart with a uniform rod, ``m0 = 0.0027 kg``, ``m1 = 0.0378 kg``, ``l1 = 0.14 m``.

    The rod's centre of mass is at ``l1/2`` and its inertia about the pivot is
    ``m1 l1²/3``, so ``l = l1/2`` and ``J = m1 l1²/12`` about the centre of
    mass. No friction. The input is the cart force in N (the document limits
    it to 0.45 N). Linearised, this gives the document's ``22.89``,
    ``350.36``, ``82.30``, ``881.83`` in :data:`FRAME_000`.
    """
    m1, l1 = 0.0378, 0.14
    return CartPole(M=0.0027, m=m1, l=l1 / 2, J=m1 * l1**2 / 12, g=9.81).check()


def cartpole_002() -> CartPole:
    """002: point-mass pendulum, ``M = 6 kg``, ``m = 2 kg``, ``L = 1 m``.

    The document's equation (11) writes ``M L² θ̈`` for the pendulum's inertia
    term; its own Lagrangian (8) gives ``m L² θ̈`` (point mass, ``J = 0``),
    which is what this preset uses and what its equation (13) implies.
    """
    return CartPole(M=6.0, m=2.0, l=1.0, J=0.0, g=9.81).check()


def cartpole_003() -> CartPole:
    """003: the laboratory rig with pivot friction and its DC-motor drive.

    ``M = 0.768 kg``, ``m = 0.104 kg``, ``l = 0.1735 m``,
    ``J = 2.839e-3 kg m²``, ``f_p = 0.1035e-3 N m s``, and
    ``F = p1 u + p2 ẋ`` with ``p1 = 11.81``, ``p2 = -0.865 N s/m``: the input
    is the motor command.

    The document calls J the inertia "with respect to the axis of rotation"
    but writes ``J + m l²`` in its equations; its measured swing period
    (1.158 s) matches ``J`` about the centre of mass (``J + m l²`` gives
    1.154 s, ``J`` about the pivot would give 0.80 s), so ``J`` is read as
    the centre-of-mass inertia. The cart's own viscous friction ``f_c`` is
    not given; it is 0 here and the back-EMF term ``p2`` damps the cart.
    """
    return CartPole(
        M=0.768,
        m=0.104,
        l=0.1735,
        J=2.839e-3,
        f_c=0.0,
        f_p=0.1035e-3,
        g=9.81,
        force_per_input=11.81,
        force_per_velocity=-0.865,
    ).check()


def reaction_wheel_004(
    a: float = 8.3**2,
    b_p: float = -0.87,
    b_r: float = 163.0,
    viscous: float = 0.008,
    coulomb: float = 0.0016,
    coulomb_sharpness: float | None = None,
) -> ReactionWheel:
    """004: reaction-wheel pendulum from its identified linear model.

    The document identifies only the lumped coefficients ``a = 8.3² = 68.89``
    (its script later uses 8.8²), ``b_p = -0.87`` and ``b_r = 163``, and
    bearing friction 0.008 (viscous) and 0.0016 (Coulomb) in units of the
    motor command. The preset measures torque in units of the command
    (``motor_gain = 1``), which fixes ``J_p = -1/b_p`` and ``J_r = 1/b_r`` in
    those units; only the product ``m l = a J_p / g`` is determined, and the
    preset takes ``m = 1``. Linearised without friction it gives the
    document's A and B in :data:`FRAME_004`.
    """
    if not b_p < 0 < b_r:
        raise ValueError(f"reaction_wheel_004: need b_p < 0 < b_r, got b_p={b_p}, b_r={b_r}")
    if not a > 0:
        raise ValueError(f"reaction_wheel_004: a must be > 0, got {a}")
    J_p = -1.0 / b_p
    g = 9.81
    return ReactionWheel(
        J_p=J_p,
        J_r=1.0 / b_r,
        m=1.0,
        l=a * J_p / g,
        motor_gain=1.0,
        viscous=viscous,
        coulomb=coulomb,
        g=g,
        coulomb_sharpness=coulomb_sharpness,
    ).check()


def double_pendulum_cart(links: str = "rods", f1: float = 0.0, f2: float = 0.0) -> DoublePendulumCart:
    """A double inverted pendulum on a cart of laboratory size (no source document).

    Cart 1.5 kg; link 1 a 0.5 kg, 0.5 m uniform rod; link 2 a 0.75 kg,
    0.75 m uniform rod: the rig of Bogdanov's report on optimal control of
    the double inverted pendulum (OGI CSE-04-006, 2004), with g = 9.81 as
    everywhere in pendjax. ``links="points"`` puts the same masses at the
    link ends instead; ``f1``, ``f2`` add joint friction (N m s/rad).
    """
    return DoublePendulumCart(M=1.5, m1=0.5, m2=0.75, l1=0.5, l2=0.75, f1=f1, f2=f2, g=9.81, links=links).check()


def qube_servo2() -> FurutaPendulum:
    """The Quanser QUBE-Servo 2 rotary pendulum (no source document; its published parameters).

    Motor ``Rm = 8.4 Ω``, ``kt = 0.042 N m/A``, ``km = 0.042 V s/rad``; arm
    ``mr = 0.095 kg``, ``Lr = 0.085 m`` (a uniform rod about one end,
    ``mr Lr²/3``); pendulum ``mp = 0.024 kg``, ``Lp = 0.129 m`` (a uniform
    rod, ``mp Lp²/12`` about its centre, pivoted at one end); viscous damping
    ``Dr = Dp = 0.0005 N m s/rad``; ``g = 9.81``. The input is the motor
    voltage; the rig's amplifier limits it to ±10 V (a controller's
    saturation, not stored in the plant).
    """
    return FurutaPendulum(
        Rm=8.4, kt=0.042, km=0.042, mr=0.095, Lr=0.085, mp=0.024, Lp=0.129, Dr=0.0005, Dp=0.0005, g=9.81
    ).check()


PRESETS: dict[str, Callable[[], Plant]] = {
    "000": cartpole_000,
    "002": cartpole_002,
    "003": cartpole_003,
    "004": reaction_wheel_004,
    "double_pendulum": double_pendulum_cart,
    "qube": qube_servo2,
}


def preset(name: str) -> Plant:
    """A plant preset by name: ``"000"`` ... ``"004"``, ``"double_pendulum"`` or ``"qube"``.

    The numbers are the source documents'; ``"qube"`` is the Quanser
    QUBE-Servo 2 rotary pendulum (:func:`qube_servo2`).
    """
    try:
        return PRESETS[name]()
    except KeyError:
        raise ValueError(f"unknown plant preset {name!r}; known: {sorted(PRESETS)}") from None
