"""Hard actuator nonlinearities and their smooth surrogates.

Smooth for gradients, hard for truth: every non-smooth element has a smooth
version with a ``sharpness`` that converges to the hard one as the sharpness
grows, and whose derivative is non-zero over the whole operating range (so
gradient descent is never stuck on a flat piece); the polynomial clip, the
cheapest, is flat from just past its limit, as the hard clip is.

The functions are the elements; the objects are how a controller or a family
is told which to use (as diffrax is given ``solver=Tsit5()``):

* an actuator limit is a :class:`Saturation`: the hard :class:`Clip`, or one
  of its smooth surrogates (:class:`SoftplusClip`, :class:`PolynomialClip`,
  :class:`AlgebraicClip`, :class:`TanhClip`), each a pytree whose ``u_max``
  and ``sharpness`` are leaves;
* the signs, switches and inner clips of a control law are :class:`Hard` or
  :class:`Smooth` (one object with the sharpness as its leaf, in place of a
  ``smooth`` flag beside a ``sharpness`` on every law).

Every smooth object is a :class:`Surrogate` that knows its hard counterpart:
:func:`harden` turns a whole controller (any pytree) into the real one, so
the hard controller that validation runs is derived from the smooth one, not
built by a second code path; :func:`with_sharpness` rescales the smooth ones.
Strings (``"softplus"``) are for a CLI or a TOML file: :func:`saturation`
parses one, once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from . import fastmath
from ._pytree import check_fields, param, pytree_dataclass, static_field

_T = TypeVar("_T")

__all__ = [
    "saturate",
    "saturate_tanh",
    "saturate_softplus",
    "saturate_algebraic",
    "saturate_polynomial",
    "smooth_sign",
    "step",
    "smooth_step",
    "blend",
    "Surrogate",
    "harden",
    "with_sharpness",
    "sharpness_of",
    "Saturation",
    "Clip",
    "TanhClip",
    "SoftplusClip",
    "AlgebraicClip",
    "PolynomialClip",
    "SATURATIONS",
    "saturation",
    "Hard",
    "Smooth",
    "Smoothing",
]


def saturate(u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
    """Hard saturation ``clip(u, -u_max, u_max)``."""
    return jnp.clip(u, -u_max, u_max)


def saturate_tanh(u: ArrayLike, u_max: ArrayLike, sharpness: ArrayLike = 1.0) -> jax.Array:
    r"""Tanh saturation with a linear core, converging to the hard clip.

    Exactly ``u`` for ``|u| ≤ c = u_max (1 - 1/k)``, ``k = sharpness ≥ 1``;
    beyond it the excess is bent by a tanh onto the limit:
    ``sign(u) (c + w tanh((|u| - c)/w))`` with ``w = u_max/k``. The pieces join
    with equal value, slope and curvature. ``k = 1`` is the classical
    ``u_max tanh(u/u_max)``; the largest gap to the clip is
    ``(1 - tanh 1) u_max / k ≈ 0.24 u_max / k``, at ``|u| = u_max``. The slope
    is positive everywhere (``sech²``, decaying like ``e^{-2k|u|/u_max}``).
    Sharpness below 1 is treated as 1. The tanh is :func:`pendjax.fastmath.tanh`
    (XLA's tanh with a derivative written to stay positive far outside).
    """
    k = jnp.maximum(sharpness, 1.0)
    width = u_max / k
    core = u_max - width
    r = jnp.abs(u)
    bent = (
        fastmath.tanh((r - core) / width)
        if fastmath.fast_smooth_enabled()
        else 1.0 - 2.0 * jax.nn.sigmoid(-2.0 * (r - core) / width)
    )  # a tanh whose derivative is not 1 - 1 = 0 far out
    return jnp.where(r > core, jnp.copysign(core + width * bent, u), u)


def saturate_softplus(u: ArrayLike, u_max: ArrayLike, sharpness: ArrayLike = 20.0) -> jax.Array:
    r"""Saturation that is nearly linear inside the limit.

    ``u - s(u - u_max) + s(-u_max - u)`` with ``s(z) = log(1 + e^{βz})/β`` and
    ``β = sharpness/u_max``. Odd, slope ``1 - σ(β(u-u_max)) - σ(β(-u_max-u))``
    (about 1 well inside, about 0 well outside, never exactly 0); the largest
    gap to the hard clip is ``log(2) u_max / sharpness`` at ``|u| = u_max``.

    Computed (fast path, the default) as
    ``sign(u) [min(r, u_max) + log1p((e₂ - e₁)/(1 + e₁))/β]``, ``r = |u|``,
    with ``e₁ = exp(-β|r - u_max|)`` and ``e₂ = exp(-β(r + u_max))``: the same
    function rearranged so that one ``log1p`` and two ``exp`` of non-positive
    arguments replace four softplus evaluations, and no term can overflow
    whatever the sharpness. Its derivatives are written out (custom JVP,
    also with respect to ``u_max`` and the sharpness), e.g.
    ``∂/∂u = (1 - e^{-2k}) [r ≤ u_max ? 1 : e₁] / ((1 + e₁)(1 + e₂))``.
    :func:`pendjax.fastmath.set_fast_smooth` ``(False)`` selects the
    reference form with ``jax.nn.softplus``.
    """
    if fastmath.fast_smooth_enabled():
        return _softplus_clip(u, u_max, sharpness / u_max)
    return _saturate_softplus_reference(u, u_max, sharpness)


def _saturate_softplus_reference(u, u_max, sharpness):
    beta = sharpness / u_max

    def half(r):
        # The same function for r ≥ 0, rearranged (s(z) = z + s(-z)) so the
        # slope far outside is a small positive number, not 1 - 1 = 0.
        return u_max - jax.nn.softplus(beta * (u_max - r)) / beta + jax.nn.softplus(beta * (-u_max - r)) / beta

    return jnp.where(u >= 0, half(u), -half(-u))


def _softplus_clip_parts(u, u_max, beta):
    r = jnp.abs(u)
    # |r - u_max| as a select, not abs: at r = u_max exactly the branch's own derivative (abs' would be 0
    # there) keeps the second derivatives right; the expressions below are smooth across it.
    e1 = jnp.exp(-beta * jnp.where(r <= u_max, u_max - r, r - u_max))
    e2 = jnp.exp(-beta * (r + u_max))
    return r, e1, e2


@jax.custom_jvp
def _softplus_clip(u, u_max, beta):
    r, e1, e2 = _softplus_clip_parts(u, u_max, beta)
    h = jnp.minimum(r, u_max) + fastmath.log1p((e2 - e1) / (1.0 + e1)) / beta
    return jnp.copysign(h, u)


def _softplus_clip_jvp(primals, tangents):
    u, u_max, beta = primals
    du, du_max, dbeta = tangents
    out = _softplus_clip(u, u_max, beta)
    r, e1, e2 = _softplus_clip_parts(u, u_max, beta)
    inside = r <= u_max
    denominator = (1.0 + e1) * (1.0 + e2)
    # From h = log((1 + c a)/(a + c))/β, a = e^{-βr}, c = e^{-β u_max}, divided through by max(a, c).
    h_r = -fastmath.expm1(-2.0 * beta * u_max) * jnp.where(inside, 1.0, e1) / denominator
    tangent = jnp.zeros_like(out) if _zero(du) else h_r * du
    if _zero(du_max) and _zero(dbeta):  # the usual case (a fixed limit): skip the other partials
        return out, tangent
    h_umax = -fastmath.expm1(-2.0 * beta * r) * jnp.where(inside, e1, 1.0) / denominator
    sign = jnp.where(u >= 0, 1.0, -1.0)
    if not _zero(du_max):
        tangent = tangent + sign * h_umax * du_max
    if not _zero(dbeta):
        tangent = tangent + sign * ((r * h_r + u_max * h_umax - jnp.abs(out)) / beta) * dbeta
    return out, tangent


def _zero(tangent):
    return isinstance(tangent, jax.custom_derivatives.SymbolicZero)


_softplus_clip.defjvp(_softplus_clip_jvp, symbolic_zeros=True)


def saturate_algebraic(u: ArrayLike, u_max: ArrayLike, sharpness: ArrayLike = 20.0) -> jax.Array:
    r"""The softplus clip's shape from square roots: cheaper, with algebraic tails.

    ``u - s(u - u_max) + s(-u_max - u)`` with the algebraic softplus
    ``s(z) = (z + sqrt(z² + w²))/2`` and ``w = 2 log(2) u_max / sharpness``,
    so that the largest gap to the hard clip, at ``|u| = u_max``, is
    ``log(2) u_max / sharpness`` as for :func:`saturate_softplus` at the same
    sharpness. Odd, infinitely differentiable, slope in (0, 1) everywhere;
    the slope's tails decay like ``(w / 2z)²`` instead of exponentially, so
    it is softer far from the limit (slope 0.9976 at ``u = 0`` and 0.0012 at
    ``|u| = 2 u_max`` for sharpness 20, against 1 - 4e-9 and 2e-9). Two square
    roots and two divisions, no exp or log: on a CPU it costs a quarter of
    the softplus clip (docs/benchmarks.md). Evaluated in forms that neither
    cancel nor overflow (``s(z) = w²/(2(sqrt(z² + w²) - z))`` for ``z ≤ 0``).
    """
    w = 2.0 * jnp.log(2.0) * u_max / sharpness
    half_w2 = 0.5 * w * w
    r = jnp.abs(u)
    z1 = r - u_max
    q1 = jnp.sqrt(z1 * z1 + w * w)
    outside = z1 > 0
    z2 = r + u_max  # s(-u_max - r): its argument is ≤ -u_max
    q2 = jnp.sqrt(z2 * z2 + w * w)
    # Forms that neither cancel nor overflow, each branch seeing 0 in place of the other's z1 (a select, not
    # min/max: at z1 = 0 exactly the branch's own derivative is needed, and no division can reach 0).
    # Inside, r - s(z1) + s(-z2) = r (1 - w² (1 + 2 u_max/(q1 + q2)) / ((q2 + z2)(q1 - z1))): relative
    # accuracy down to the smallest u. Outside, u_max - (w²/2)/(q1 + z1) + (w²/2)/(q2 + z2).
    z_in = jnp.where(outside, 0.0, z1)
    inside_part = r * (1.0 - w * w * (1.0 + 2.0 * u_max / (q1 + q2)) / ((q2 + z2) * (q1 - z_in)))
    outside_part = u_max - half_w2 / (q1 + jnp.where(outside, z1, 0.0)) + half_w2 / (q2 + z2)
    return jnp.copysign(jnp.where(outside, outside_part, inside_part), u)


def saturate_polynomial(u: ArrayLike, u_max: ArrayLike, sharpness: ArrayLike = 20.0) -> jax.Array:
    r"""A piecewise-polynomial smooth clip: exactly linear inside, exactly the limit outside, C² between.

    ``sign(u) [min(r, u_max + h) - 2h t³ (1 - t/2)]`` with ``r = |u|``,
    ``t = clip((r - u_max + h)/(2h), 0, 1)`` and ``h = 16 log(2) u_max /
    (3 sharpness)``: ``u`` itself for ``|u| ≤ u_max - h``, ``±u_max`` for
    ``|u| ≥ u_max + h``, and between them the slope falls from 1 to 0 as the
    smoothstep ``1 - 3t² + 2t³``, so value, slope and curvature are continuous
    (C², not C∞: the third derivative jumps at the two knots). The largest gap
    to the hard clip, ``3h/16 = log(2) u_max / sharpness`` at ``|u| = u_max``,
    is the softplus clip's at the same sharpness. Unlike the other smooth
    kinds its slope is exactly 0 beyond ``u_max + h`` (the softplus clip's is
    ``e^{-sharpness(|u|/u_max - 1)}`` there, below 1e-8 from ``1.9 u_max`` at
    sharpness 20): a gradient through a deeply saturated input is zero, as
    with the hard clip. No transcendental function, about ten arithmetic
    operations: the cheapest of the smooth kinds (docs/benchmarks.md); its
    derivatives are written out (custom JVP, also with respect to ``u_max``
    and the sharpness). Sharpness below ``16 log(2)/3 ≈ 3.70`` is treated as that value (``h ≤ u_max``,
    so the function stays odd and linear at 0).
    """
    h = jnp.minimum((16.0 * math.log(2.0) / 3.0) / sharpness, 1.0) * u_max
    return _polynomial_clip(u, u_max, h)


def _polynomial_t(u, u_max, h):
    return jnp.clip((jnp.abs(u) - u_max + h) / (2.0 * h), 0.0, 1.0)


@jax.custom_jvp
def _polynomial_clip(u, u_max, h):
    r = jnp.abs(u)
    t = _polynomial_t(u, u_max, h)
    bent = jnp.minimum(r, u_max + h) - 2.0 * h * (t * t * t) * (1.0 - 0.5 * t)
    # The limit itself outside (the expression above rounds to u_max + 1 ulp there).
    return jnp.copysign(jnp.where(t < 1.0, bent, u_max), u)


def _polynomial_clip_jvp(primals, tangents):
    # Written out, as for the softplus clip: JAX's own derivative of the clip, the cube and the selects costs
    # more in the reverse pass than the function itself. With g(r) the clip for r = |u| ≥ 0 and s = 1 - 3t² + 2t³:
    # ∂g/∂r = s, ∂g/∂u_max = 1 - s, ∂g/∂h = -3t²(1 - t)² (each 0 or 1 on the linear and flat pieces).
    u, u_max, h = primals
    du, du_max, dh = tangents
    out = _polynomial_clip(u, u_max, h)
    t = _polynomial_t(u, u_max, h)
    slope = 1.0 - t * t * (3.0 - 2.0 * t)
    tangent = jnp.zeros_like(out) if _zero(du) else slope * du
    if _zero(du_max) and _zero(dh):  # the usual case (a fixed limit): skip the other partials
        return out, tangent
    sign = jnp.where(u >= 0, 1.0, -1.0)
    if not _zero(du_max):
        tangent = tangent + sign * (1.0 - slope) * du_max
    if not _zero(dh):
        tangent = tangent - sign * (3.0 * t * t * (1.0 - t) ** 2) * dh
    return out, tangent


_polynomial_clip.defjvp(_polynomial_clip_jvp, symbolic_zeros=True)


def smooth_sign(z: ArrayLike, sharpness: ArrayLike) -> jax.Array:
    """``tanh(sharpness · z)``, the smooth ``sign(z)`` (:func:`pendjax.fastmath.tanh`)."""
    return fastmath.tanh(sharpness * z)


def step(z: jax.Array) -> jax.Array:
    """Hard switch: 1 where ``z > 0``, else 0 (as ``z``'s dtype)."""
    return (z > 0).astype(jnp.result_type(z, float))


def smooth_step(z: ArrayLike, sharpness: ArrayLike) -> jax.Array:
    """``sigmoid(sharpness · z)``, the smooth :func:`step` (:func:`pendjax.fastmath.sigmoid`)."""
    return fastmath.sigmoid(sharpness * z)


def blend(weight: ArrayLike, a: Any, b: Any) -> Any:
    """``weight · a + (1 - weight) · b``: a switch between two signals by a weight in [0, 1]."""
    return jax.tree.map(lambda x, y: weight * x + (1.0 - weight) * y, a, b)


class Surrogate:
    """An element that has a hard counterpart: a smooth surrogate, or the hard element itself.

    Subclasses define :meth:`hard`; smooth ones set ``is_smooth = True`` and
    have a ``sharpness`` leaf. :func:`harden`, :func:`with_sharpness` and
    :func:`sharpness_of` find them anywhere in a pytree (a controller, a
    family), so a user's own law made of these objects gets the same
    treatment as pendjax's.
    """

    is_smooth: ClassVar[bool] = False

    def hard(self) -> Any:
        """The hard element this one stands for (``self`` for a hard one)."""
        return self

    def check(self) -> Any:
        """Validate the constrained fields (a sharpness must be positive and finite); return ``self``."""
        check_fields(self)
        return self


def _is_surrogate(node: Any) -> bool:
    return isinstance(node, Surrogate)


def _opaque_dataclass(node: Any) -> bool:
    """A dataclass instance JAX sees as one leaf (not registered as a pytree): a user's own law or family."""
    if not dataclasses.is_dataclass(node) or isinstance(node, type) or _is_surrogate(node):
        return False
    return jax.tree_util.treedef_is_leaf(jax.tree.structure(node))


def _map_surrogates(f: Callable[[Any], Any], tree: Any) -> Any:
    """``f`` applied to every :class:`Surrogate` in ``tree``, also inside dataclasses JAX does not see into."""

    def one(node):
        if _is_surrogate(node):
            return f(node)
        if _opaque_dataclass(node):
            changes = {}
            for field in dataclasses.fields(node):
                value = getattr(node, field.name)
                new = _map_surrogates(f, value)
                if new is not value:
                    changes[field.name] = new
            return dataclasses.replace(node, **changes) if changes else node
        return node

    def is_leaf(node):
        return _is_surrogate(node) or _opaque_dataclass(node)

    return jax.tree.map(one, tree, is_leaf=is_leaf)


def _surrogates(tree: Any) -> list:
    found: list = []

    def collect(o):
        found.append(o)
        return o

    _map_surrogates(collect, tree)
    return found


def _sharpened(node: Any) -> bool:
    """A smooth surrogate with a sharpness of its own (a boundary layer's width is a law's parameter, not one)."""
    return _is_surrogate(node) and node.is_smooth and hasattr(node, "sharpness")


def harden(tree: _T) -> _T:
    """``tree`` with every :class:`Surrogate` in it replaced by its hard counterpart.

    Hard for truth: a controller built with smooth limits, signs and switches
    for gradients becomes the real one (hard clip, sign, switch). Pytrees and
    dataclasses (also ones not registered with JAX) are searched; anything
    else (a plain function, a neural network's own activations) is kept.

    Parameters
    ----------
    tree : any
        A controller, a family, or any pytree holding them.

    Returns
    -------
    the same structure, each smooth surrogate replaced by ``surrogate.hard()``

    Examples
    --------
    >>> from pendjax.actuators import SoftplusClip, Clip, harden
    >>> harden({"limit": SoftplusClip(0.45)})["limit"] == Clip(0.45)
    True
    """
    return _map_surrogates(lambda o: o.hard(), tree)


def with_sharpness(tree: _T, sharpness: float | jax.Array) -> _T:
    """``tree`` with the ``sharpness`` of every smooth :class:`Surrogate` in it set to ``sharpness``.

    Every one is set to the same value: a built controller whose elements
    had different sharpnesses loses their ratios. pendjax's families keep
    theirs, since they derive a supervisor's sharper sigmoids (2.5 times
    their ``smoothing``) when they build, from the objects this sets.

    Parameters
    ----------
    tree : any
        A controller, a family, or any pytree or dataclass holding them.
    sharpness : float or jax.Array
        The new sharpness (may be traced).
    """
    return _map_surrogates(lambda o: dataclasses.replace(o, sharpness=sharpness) if _sharpened(o) else o, tree)


def sharpness_of(tree: Any) -> Any:
    """The ``sharpness`` of the first smooth :class:`Surrogate` in ``tree``, as it is held (``None`` if none).

    A number or an array (traced inside ``jit``); in pytree order, so for a
    tree of several sharpnesses it is one of them, not a summary.
    """
    found = [o.sharpness for o in _surrogates(tree) if _sharpened(o)]
    return found[0] if found else None


@pytree_dataclass
class Saturation(Surrogate):
    """An actuator limit ``|u| ≤ u_max``: the base of :class:`Clip` and its smooth surrogates.

    Call it on an input: ``limit(u)``. ``u_max`` is a pytree leaf, so two
    limits that differ in value share one compiled program; the class (hard
    or which smooth form) is structure.

    Parameters
    ----------
    u_max : float or jax.Array
        The limit, in the units of the input (N for a cart force).
    """

    u_max: float | jax.Array = param(unit="input units", constraint="positive", doc="actuator limit")

    def __post_init__(self) -> None:
        if type(self) is Saturation:
            raise TypeError(
                "Saturation is the base class of actuator limits: make Clip(u_max) (the hard clip), "
                "SoftplusClip(u_max, sharpness), PolynomialClip(...), ..., or parse a word with "
                "pendjax.actuators.saturation(kind, u_max, sharpness)"
            )

    def __call__(self, u: ArrayLike) -> jax.Array:
        """The limited input, elementwise (any shape)."""
        return self.clip(u, self.u_max)

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        """This limit's form applied with another bound ``u_max`` (for a limit computed inside a law)."""
        raise NotImplementedError(f"{type(self).__name__} does not define clip(u, u_max)")

    def check(self) -> Saturation:
        """Validate ``u_max`` (and ``sharpness``): positive, finite; return ``self``."""
        check_fields(self)
        return self

    def hard(self) -> Saturation:
        """The real limit: the hard :class:`Clip` for a smooth form, ``self`` for a hard one (a user's own, too)."""
        return Clip(self.u_max) if self.is_smooth else self


@pytree_dataclass
class Clip(Saturation):
    """The real actuator: hard saturation ``clip(u, -u_max, u_max)`` (:func:`saturate`)."""

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return saturate(u, u_max)

    def hard(self) -> Clip:
        return self


@pytree_dataclass
class _SmoothClip(Saturation):
    is_smooth: ClassVar[bool] = True
    sharpness: float | jax.Array = param(default=20.0, constraint="positive", doc="sharpness of the smooth form")


@pytree_dataclass
class TanhClip(_SmoothClip):
    """:func:`saturate_tanh`: a linear core bent onto the limit by a tanh (sharpness 1: ``u_max tanh(u/u_max)``)."""

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return saturate_tanh(u, u_max, self.sharpness)


@pytree_dataclass
class SoftplusClip(_SmoothClip):
    """:func:`saturate_softplus`: nearly linear inside, corner gap ``log(2) u_max / sharpness``; the families' default."""

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return saturate_softplus(u, u_max, self.sharpness)


@pytree_dataclass
class AlgebraicClip(_SmoothClip):
    """:func:`saturate_algebraic`: the softplus clip's shape from square roots (cheaper, algebraic tails)."""

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return saturate_algebraic(u, u_max, self.sharpness)


@pytree_dataclass
class PolynomialClip(_SmoothClip):
    """:func:`saturate_polynomial`: C² piecewise polynomial, exactly linear inside and flat outside; the cheapest."""

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return saturate_polynomial(u, u_max, self.sharpness)


#: The names :func:`saturation` parses (a CLI's or a TOML file's words), and the classes they stand for.
SATURATIONS: dict[str, type[Saturation]] = {
    "hard": Clip,
    "tanh": TanhClip,
    "softplus": SoftplusClip,
    "algebraic": AlgebraicClip,
    "polynomial": PolynomialClip,
}


def saturation(kind: str, u_max: float, sharpness: float = 20.0) -> Saturation:
    """Parse a limit's name (``"hard"``, ``"softplus"``, ...; :data:`SATURATIONS`) into its object.

    For words a user types (a CLI flag, a TOML key); in Python, make the
    object (``SoftplusClip(0.45)``).

    Raises
    ------
    ValueError
        Naming ``kind`` and the names known, if ``kind`` is not one of them.
    """
    cls = SATURATIONS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"saturation kind must be one of {tuple(SATURATIONS)}, got {kind!r}")
    return cls(u_max) if cls is Clip else cls(u_max, sharpness)  # type: ignore[call-arg]


@pytree_dataclass
class Hard(Surrogate):
    """The hard elements of a control law: sign, step and clip as they are.

    The default ``smoothing`` of pendjax's laws; :class:`Smooth` is its
    surrogate. Methods take the ``gain`` a law scales its argument by for the
    smooth form (ignored here).
    """

    def sign(self, z: ArrayLike, gain: ArrayLike = 1.0, at_zero: float = 0.0) -> jax.Array:
        """``sign(z)``, with ``at_zero`` where ``z == 0`` (1 for a swing-up law, which must push from rest)."""
        z = jnp.asarray(z)
        return jnp.where(z == 0, at_zero, jnp.sign(z))

    def step(self, z: jax.Array, gain: ArrayLike = 1.0) -> jax.Array:
        """:func:`step`: 1 where ``z > 0``, else 0."""
        return step(z)

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        """:func:`saturate`."""
        return saturate(u, u_max)


@pytree_dataclass
class Smooth(Surrogate):
    """The smooth surrogates of a law's elements, all at one ``sharpness`` (a leaf).

    ``sign(z) → tanh(sharpness · gain · z)`` (:func:`smooth_sign`),
    ``step(z) → σ(sharpness · gain · z)`` (:func:`smooth_step`) and
    ``clip(u, u_max) →`` the ``limit`` form's clip at the same sharpness
    (:class:`SoftplusClip` by default). :meth:`hard` is :class:`Hard`.

    Parameters
    ----------
    sharpness : float
        In the units of 1/z of each element the law applies it to.
    limit : type of Saturation
        Static: the smooth clip's form.
    """

    is_smooth: ClassVar[bool] = True
    sharpness: float | jax.Array = param(default=20.0, constraint="positive")
    limit: type[Saturation] = static_field(default=SoftplusClip)

    def __post_init__(self) -> None:
        if not (isinstance(self.limit, type) and issubclass(self.limit, Saturation) and self.limit.is_smooth):
            raise ValueError(
                "Smooth.limit must be a smooth Saturation class (SoftplusClip, PolynomialClip, AlgebraicClip, "
                f"TanhClip or your own), got {self.limit!r}"
            )

    def sign(self, z: ArrayLike, gain: ArrayLike = 1.0, at_zero: float = 0.0) -> jax.Array:
        return smooth_sign(z, self.sharpness * gain)

    def step(self, z: jax.Array, gain: ArrayLike = 1.0) -> jax.Array:
        return smooth_step(z, self.sharpness * gain)

    def clip(self, u: ArrayLike, u_max: float | jax.Array) -> jax.Array:
        return self.limit(u_max, self.sharpness).clip(u, u_max)  # type: ignore[call-arg]

    def hard(self) -> Hard:
        return Hard()


#: What a law's ``smoothing`` field takes.
Smoothing = Hard | Smooth
