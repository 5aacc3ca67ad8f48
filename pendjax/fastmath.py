"""Fast, accurate sine and cosine of the same angle, for rollouts.

XLA's CPU ``sin`` and ``cos`` are scalar-ish library calls that cost far
more than the rest of a pendulum's dynamics, and the dynamics call both of
the same angle in every integrator stage. :func:`sincos` does one range
reduction for both and evaluates two short polynomials that XLA vectorises:

1. ``k = round(x · 2/π)``, ``r = x - k·π/2`` by Cody–Waite reduction with
   π/2 split in three parts whose leading parts have few enough bits that
   ``k · C_i`` is exact (float64: 33 + 33 + 53 bits, exact products for
   ``|k| < 2^20``, i.e. ``|x| < 1.6e6`` rad; float32, in four parts:
   11 + 11 + 11 + 24 bits, ``|k| < 2^13``, ``|x| < 1.2e4`` rad);
2. ``sin r`` and ``cos r`` on ``|r| ≤ π/4`` by their Taylor polynomials,
   truncated where the first omitted term is below 0.05 ulp (float64: up to
   r¹⁷ and r¹⁶; float32: r⁹ and r¹⁰), in Horner form in r²;
3. the quadrant ``k mod 4`` picks and signs the two with ``where``.

Accuracy, measured against numpy's extended precision on 10⁶ random
arguments (``tests/test_fastmath.py`` asserts it): float64 within 1.9 ulp
of the exact result for ``|x| ≤ 1e3`` rad and 2.7 ulp up to ``1e6`` rad;
float32 within 1.9 ulp up to 100 rad, 2.1 ulp up to ``1e3`` and 2.8 ulp up
to ``1e4`` rad (numpy's own functions: 0.5 ulp). Beyond the exact-product
range the reduction loses accuracy gradually; angles there mean more than
250,000 (float32: 2,000) revolutions.

Derivatives: a custom JVP gives ``d sin = cos · dx``, ``d cos = -sin · dx``
from the same kernel's values, so gradients of any order use it too.

It is an implementation detail of the plants' dynamics and can be switched
off: :func:`set_fast_trig` (or the environment variable
``PENDJAX_FAST_TRIG=0`` at import) makes :func:`sincos` return
``jnp.sin, jnp.cos``; :func:`fast_trig` does the same for a ``with`` block.
The switch is read when a function is traced; :func:`pendjax.simulate` and
:func:`pendjax.simulate_batch` key their compiled programs on it.
"""

from __future__ import annotations

import contextlib
import os

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["sincos", "fast_sincos", "fast_trig", "set_fast_trig", "fast_trig_enabled", "matvec"]

_ENABLED = os.environ.get("PENDJAX_FAST_TRIG", "1").strip().lower() not in ("0", "false", "no", "off")

# π/2 = C1 + C2 + C3 (+ C4) (+ < 1e-37 for float64, < 1e-19 for float32): the leading parts are π/2
# rounded towards zero to 33 (float32: 11) significant bits, each next part the remainder likewise, the
# last one the remainder rounded; computed from π to 80 digits (Machin's formula, decimal arithmetic).
# tests/test_fastmath.py re-derives them. float32 takes four parts: with three, the rounded last
# product limits the relative accuracy near the zeros of sin and cos.
_SPLIT = {
    np.dtype("float64"): (1.5707963267341256, 6.077100506303966e-11, 2.0222662487959506e-21),
    np.dtype("float32"): (1.5703125, 4.837512969970703e-4, 7.549533620476723e-08, 2.5633440682570896e-12),
}
_TWO_OVER_PI = 0.6366197723675814


def _taylor(odd: bool, last: int):
    """Coefficients of sin (odd) or cos (even) Taylor series in r², highest first, up to r^last."""
    from math import factorial

    powers = range(1 if odd else 0, last + 1, 2)
    return [(-1) ** (p // 2) / factorial(p) for p in powers][::-1]


_POLY = {
    np.dtype("float64"): (_taylor(True, 17), _taylor(False, 16)),
    np.dtype("float32"): (_taylor(True, 9), _taylor(False, 10)),
}


def _horner(coeffs, z):
    acc = jnp.asarray(coeffs[0], z.dtype)
    for c in coeffs[1:]:
        acc = acc * z + jnp.asarray(c, z.dtype)
    return acc


@jax.custom_jvp
def fast_sincos(x):
    """``(sin x, cos x)`` by the shared reduction and polynomials, whatever the switch says.

    ``x``: a float32 or float64 array (any shape); other dtypes are computed in float32.
    """
    x = jnp.asarray(x)
    if x.dtype not in _SPLIT:
        x = x.astype(jnp.float32)
    dt = x.dtype
    k = jnp.round(x * jnp.asarray(_TWO_OVER_PI, dt))
    r = x
    for part in _SPLIT[dt]:
        r = r - k * jnp.asarray(part, dt)
    z = r * r
    sin_poly, cos_poly = _POLY[dt]
    s = r * _horner(sin_poly, z)
    c = _horner(cos_poly, z)
    q = k - 4.0 * jnp.floor(k * 0.25)  # quadrant 0..3, kept in floating point so XLA keeps it vectorised
    odd = (q == 1.0) | (q == 3.0)
    sin_x = jnp.where(odd, c, s) * jnp.where(q >= 2.0, -1.0, 1.0).astype(dt)
    cos_x = jnp.where(odd, s, c) * jnp.where((q == 1.0) | (q == 2.0), -1.0, 1.0).astype(dt)
    return sin_x, cos_x


@fast_sincos.defjvp
def _fast_sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = fast_sincos(x)
    dx = jnp.asarray(dx, s.dtype)
    return (s, c), (c * dx, -s * dx)


def sincos(x):
    """``(sin x, cos x)``: :func:`fast_sincos` when the switch is on (default), else ``jnp.sin``, ``jnp.cos``."""
    if _ENABLED:
        return fast_sincos(x)
    return jnp.sin(x), jnp.cos(x)


def fast_trig_enabled() -> bool:
    """Whether :func:`sincos` uses the fast path (read at trace time)."""
    return _ENABLED


def set_fast_trig(enabled: bool) -> None:
    """Switch the fast trigonometric path on or off for functions traced from now on."""
    global _ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    _ENABLED = enabled


@contextlib.contextmanager
def fast_trig(enabled: bool):
    """``with fast_trig(False): ...`` traces the block with ``jnp.sin``/``jnp.cos``."""
    global _ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    previous, _ENABLED = _ENABLED, enabled
    try:
        yield
    finally:
        _ENABLED = previous


#: Largest number of columns :func:`matvec` unrolls.
_UNROLL_COLUMNS = 8


def matvec(A, x):
    """``A @ x`` for a small matrix ``A`` (m, n) and vector ``x`` (n,), as unrolled products.

    XLA's CPU backend compiles a tiny ``dot`` inside a vmapped, scanned step
    to a separate matrix kernel that does not fuse with the elementwise
    dynamics around it; written out as ``Σ_j A[:, j] x[j]`` (left to right)
    it fuses, which made an isolated batched rollout step 1.6× (float64) to 2.5×
    (float32) faster. Falls back to ``@`` for more than 8 columns. ``x``
    may also be a tuple of ``n`` arrays of shape (B,) (the component layout
    of batched rollouts); the result is then (m, B).
    """
    A = jnp.asarray(A)
    if isinstance(x, tuple):
        if A.ndim != 2 or A.shape[1] != len(x):
            raise ValueError(f"matvec: A of shape {A.shape} does not match {len(x)} state components")
        acc = A[:, 0:1] * x[0]
        for j in range(1, len(x)):
            acc = acc + A[:, j:j + 1] * x[j]
        return acc
    x = jnp.asarray(x)
    if A.ndim != 2 or x.ndim != 1 or A.shape[1] > _UNROLL_COLUMNS or A.shape[1] != x.shape[0]:
        return A @ x
    acc = A[:, 0] * x[0]
    for j in range(1, A.shape[1]):
        acc = acc + A[:, j] * x[j]
    return acc
