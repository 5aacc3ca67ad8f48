"""Hard actuator nonlinearities and their smooth surrogates.

Smooth for gradients, hard for truth: every non-smooth element has a smooth
version with a ``sharpness`` that converges to the hard one as the sharpness
grows, and whose derivative is non-zero over the whole operating range (so
gradient descent is never stuck on a flat piece).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._pytree import check_fields, param, pytree_dataclass, static_field

__all__ = [
    "saturate",
    "saturate_tanh",
    "saturate_softplus",
    "smooth_sign",
    "step",
    "smooth_step",
    "blend",
    "Saturation",
]


def saturate(u, u_max):
    """Hard saturation ``clip(u, -u_max, u_max)``."""
    return jnp.clip(u, -u_max, u_max)


def saturate_tanh(u, u_max, sharpness=1.0):
    r"""Tanh saturation with a linear core, converging to the hard clip.

    Exactly ``u`` for ``|u| ≤ c = u_max (1 - 1/k)``, ``k = sharpness ≥ 1``;
    beyond it the excess is bent by a tanh onto the limit:
    ``sign(u) (c + w tanh((|u| - c)/w))`` with ``w = u_max/k``. The pieces join
    with equal value, slope and curvature. ``k = 1`` is the classical
    ``u_max tanh(u/u_max)``; the largest gap to the clip is
    ``(1 - tanh 1) u_max / k ≈ 0.24 u_max / k``, at ``|u| = u_max``. The slope
    is positive everywhere (``sech²``, decaying like ``e^{-2k|u|/u_max}``).
    Sharpness below 1 is treated as 1.
    """
    k = jnp.maximum(sharpness, 1.0)
    width = u_max / k
    core = u_max - width
    r = jnp.abs(u)
    # tanh(z) = 1 - 2σ(-2z): the same value, but its derivative stays positive
    # (not 1 - tanh² = 0) far outside the limit.
    bent = 1.0 - 2.0 * jax.nn.sigmoid(-2.0 * (r - core) / width)
    return jnp.where(r > core, jnp.sign(u) * (core + width * bent), u)


def saturate_softplus(u, u_max, sharpness=20.0):
    r"""Saturation that is nearly linear inside the limit.

    ``u - s(u - u_max) + s(-u_max - u)`` with ``s(z) = log(1 + e^{βz})/β`` and
    ``β = sharpness/u_max``. Odd, slope ``1 - σ(β(u-u_max)) - σ(β(-u_max-u))``
    (about 1 well inside, about 0 well outside, never exactly 0); the largest
    gap to the hard clip is ``log(2) u_max / sharpness`` at ``|u| = u_max``.
    """
    beta = sharpness / u_max

    def half(r):
        # The same function for r ≥ 0, rearranged (s(z) = z + s(-z)) so the
        # slope far outside is a small positive number, not 1 - 1 = 0.
        return u_max - jax.nn.softplus(beta * (u_max - r)) / beta + jax.nn.softplus(beta * (-u_max - r)) / beta

    return jnp.where(u >= 0, half(u), -half(-u))


def smooth_sign(z, sharpness):
    """``tanh(sharpness · z)``, the smooth ``sign(z)``."""
    return jnp.tanh(sharpness * z)


def step(z):
    """Hard switch: 1 where ``z > 0``, else 0 (as ``z``'s dtype)."""
    return (z > 0).astype(jnp.result_type(z, float))


def smooth_step(z, sharpness):
    """``sigmoid(sharpness · z)``, the smooth :func:`step`."""
    return jax.nn.sigmoid(sharpness * z)


def blend(weight, a, b):
    """``weight · a + (1 - weight) · b``: a switch between two signals by a weight in [0, 1]."""
    return jax.tree.map(lambda x, y: weight * x + (1.0 - weight) * y, a, b)


_SATURATIONS = ("hard", "tanh", "softplus", "none")


@pytree_dataclass
class Saturation:
    """An actuator limit ``|u| ≤ u_max`` in one of several forms.

    Parameters
    ----------
    u_max : float
        The limit, in the units of the input (N for a cart force).
    kind : {"hard", "tanh", "softplus", "none"}
        Static. ``"hard"`` is the real actuator; ``"tanh"``
        (:func:`saturate_tanh`) and ``"softplus"`` (:func:`saturate_softplus`)
        are smooth surrogates; ``"none"`` disables the limit.
    sharpness : float
        Sharpness of the smooth forms (ignored by ``"hard"`` and ``"none"``).
    """

    u_max: float = param(unit="input units", constraint="positive", doc="actuator limit")
    kind: str = static_field("hard")
    sharpness: float = param(20.0, constraint="positive", doc="sharpness of the smooth forms")

    def __post_init__(self):
        if self.kind not in _SATURATIONS:
            raise ValueError(f"Saturation.kind must be one of {_SATURATIONS}, got {self.kind!r}")

    def __call__(self, u):
        if self.kind == "hard":
            return saturate(u, self.u_max)
        if self.kind == "tanh":
            return saturate_tanh(u, self.u_max, self.sharpness)
        if self.kind == "softplus":
            return saturate_softplus(u, self.u_max, self.sharpness)
        return u

    def check(self) -> "Saturation":
        """Validate ``u_max`` and ``sharpness`` (positive, finite); return ``self``."""
        check_fields(self)
        return self

    def hard(self) -> "Saturation":
        """The same limit as the real, hard clip."""
        return Saturation(self.u_max, "hard", self.sharpness)

    def smooth(self, kind: str = "softplus", sharpness: float | None = None) -> "Saturation":
        """The same limit as a smooth surrogate."""
        return Saturation(self.u_max, kind, self.sharpness if sharpness is None else sharpness)
