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
By default the fast path is on where it was measured faster, the CPU
backend (:data:`FAST_BY_DEFAULT`), and off on GPU and TPU, whose own
functions are hardware-assisted.
The switch is read when a function is traced; :func:`pendjax.simulate` and
:func:`pendjax.simulate_batch` key their compiled programs on it.

The smooth surrogates of actuator limits and switches (tanh, sigmoid,
softplus and the softplus clip of :mod:`pendjax.actuators`) are where the
smooth rollouts of tuning spend their time. Measured inside the batched
rollout on the CPU backend (``pendjax bench smooth``, docs/benchmarks.md),
XLA's ``log1p`` and ``expm1`` cost 2-3 times a polynomial kernel, while its
``exp`` and ``tanh`` are as fast as anything written here, and every
multiply-add counts (about 1.5 cycles per element there). So:

* :func:`fast_expm1` (and :func:`fast_exp`): ``n = round(x / ln 2)``,
  ``r = x - n ln 2`` (Cody–Waite, ln 2 split so that ``n · hi`` is exact),
  ``expm1 r`` by its Taylor polynomial on ``|r| ≤ ln(2)/2`` (float64: to
  r¹³, float32: to r⁸), ``2ⁿ`` assembled from its exponent bits, and
  ``expm1 x = 2ⁿ expm1 r + (2ⁿ - 1)``, exact near 0;
* :func:`fast_log1p` (``q > -1``): near 0 (``1 + q ∈ [√½, √2)``)
  ``2 atanh(q/(2+q))``; elsewhere ``1 + q = 2ᵉ m`` with ``m ∈ [√½, √2)``
  from its bits and ``log m = 2 atanh((m-1)/(m+1))``; the series in
  ``s²`` (``|s| ≤ 0.172``; float64 to s²¹, float32 to s⁹);
* :func:`fast_softplus` ``= max(z, 0) + log1p(exp(-|z|))``;
* :func:`tanh` is XLA's, :func:`sigmoid` is ``(1 + tanh(z/2))/2`` (one
  tanh instead of an exp and a division), both with derivatives written
  with ``exp(-|z|)`` so that they stay positive far out, where
  ``1 - tanh²`` and ``σ(1 - σ)`` round to 0.

Measured accuracy (``tests/test_fastmath.py`` asserts it, against extended
precision on random arguments over ±1, ±50 and ±700, float64 and float32):
``fast_exp`` within 1.5 ulp, ``fast_expm1`` 2 ulp, ``fast_log1p`` and
``fast_softplus`` 4 ulp. :func:`set_fast_smooth`, :func:`fast_smooth` and
``PENDJAX_FAST_SMOOTH=0`` switch :func:`expm1`, :func:`log1p`,
:func:`softplus`, :func:`tanh` and :func:`sigmoid` back to JAX's own
functions, exactly as the trigonometric switch does.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

__all__ = [
    "sincos",
    "fast_sincos",
    "fast_trig",
    "set_fast_trig",
    "fast_trig_enabled",
    "matvec",
    "fast_expm1",
    "fast_exp",
    "fast_log1p",
    "fast_softplus",
    "expm1",
    "log1p",
    "tanh",
    "sigmoid",
    "softplus",
    "fast_smooth",
    "set_fast_smooth",
    "fast_smooth_enabled",
    "switches",
    "switched",
    "FAST_BY_DEFAULT",
]


def _env_switch(name):
    """True/False from the environment, or None (unset, or "auto"): the default of the backend."""
    value = os.environ.get(name, "auto").strip().lower()
    if value in ("auto", ""):
        return None
    return value not in ("0", "false", "no", "off")


#: Where the fast kernels are the default: measured faster on the CPU backend (docs/benchmarks.md). On GPU
#: and TPU XLA's own sin, cos, exp and log1p are hardware-assisted and the kernels are unmeasured, so they
#: are off there unless switched on.
FAST_BY_DEFAULT = {"cpu": True}

_ENABLED = _env_switch("PENDJAX_FAST_TRIG")
_SMOOTH_ENABLED = _env_switch("PENDJAX_FAST_SMOOTH")


def _backend_default() -> bool:
    return FAST_BY_DEFAULT.get(jax.default_backend(), False)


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
def fast_sincos(x: ArrayLike) -> tuple[jax.Array, jax.Array]:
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


def sincos(x: ArrayLike) -> tuple[jax.Array, jax.Array]:
    """``(sin x, cos x)``: :func:`fast_sincos` when the switch is on (default), else ``jnp.sin``, ``jnp.cos``."""
    if fast_trig_enabled():
        return fast_sincos(x)
    return jnp.sin(x), jnp.cos(x)


def fast_trig_enabled() -> bool:
    """Whether :func:`sincos` uses the fast path.

    Read at trace time; the default is :data:`FAST_BY_DEFAULT` of the backend.
    """
    return _backend_default() if _ENABLED is None else _ENABLED


def set_fast_trig(enabled: bool) -> None:
    """Switch the fast trigonometric path on or off for functions traced from now on."""
    global _ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    _ENABLED = enabled


@contextlib.contextmanager
def fast_trig(enabled: bool) -> Iterator[None]:
    """``with fast_trig(False): ...`` traces the block with ``jnp.sin``/``jnp.cos``."""
    global _ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    previous, _ENABLED = _ENABLED, enabled
    try:
        yield
    finally:
        _ENABLED = previous


# ---------------------------------------------------------------------------------------------------------------
# Exponential-family kernels for the smooth surrogates.


def _ln2_split(bits: int):
    """ln 2 = hi + lo, ``hi`` rounded towards zero to ``bits`` significant bits (so ``n · hi`` is exact for small n)."""
    from decimal import Decimal, getcontext

    getcontext().prec = 60
    ln2 = Decimal(2).ln()
    m, e = np.frexp(float(ln2))
    hi = float(np.floor(m * 2.0**bits) / 2.0**bits * 2.0**e)
    return hi, float(ln2 - Decimal(hi))


# Per dtype: ints of the same width, mantissa bits, exponent bias, ln 2 split (hi has 53-11 resp. 24-8 bits:
# n·hi is exact for |n| ≤ 1024 resp. 128), the clamp of exp's argument, and the polynomial degrees.
_EXP_FORMAT = {
    np.dtype("float64"): dict(
        int=np.int64, mant=52, bias=1023, ln2=_ln2_split(42), clamp=710.0, n_min=-1023, exp_degree=13, log_terms=11
    ),
    np.dtype("float32"): dict(
        int=np.int32, mant=23, bias=127, ln2=_ln2_split(16), clamp=89.0, n_min=-127, exp_degree=8, log_terms=5
    ),
}


def _exp_coefficients(degree):
    """1/k! for k = degree .. 2 (Horner order): expm1 r = r + r² Q(r)."""
    from math import factorial

    return [1.0 / factorial(k) for k in range(degree, 1, -1)]


def _log_coefficients(terms):
    """2/(2k+1) for k = terms-1 .. 0: log m = s P(s²), s = (m-1)/(m+1)."""
    return [2.0 / (2 * k + 1) for k in range(terms - 1, -1, -1)]


def _float(x):
    x = jnp.asarray(x)
    if x.dtype not in _EXP_FORMAT:
        x = x.astype(jnp.float32)
    return x


def _exp_parts(x):
    """``(scale, p, mult)`` with ``exp x = (scale + scale p) mult``.

    ``scale = 2ⁿ`` (n ≤ 1023), ``p = expm1 r``, mult ∈ {1, 2}.
    """
    dt = x.dtype
    f = _EXP_FORMAT[dt]
    hi, lo = f["ln2"]
    xc = jnp.clip(x, -f["clamp"], f["clamp"])
    n = jnp.clip(jnp.round(xc * jnp.asarray(1.0 / np.log(2.0), dt)), f["n_min"], f["bias"] + 1)
    r = (xc - n * jnp.asarray(hi, dt)) - n * jnp.asarray(lo, dt)
    p = r + (r * r) * _horner(_exp_coefficients(f["exp_degree"]), r)
    big = n > f["bias"]  # 2^(bias+1) is not a finite float; build 2^bias and double at the end
    n_int = (n - big.astype(dt)).astype(f["int"])
    scale = jax.lax.bitcast_convert_type((n_int + f["bias"]) << f["mant"], dt)
    return scale, p, jnp.where(big, jnp.asarray(2.0, dt), jnp.asarray(1.0, dt))


def _exp_kernel(x):
    scale, p, mult = _exp_parts(x)
    return (scale + scale * p) * mult


def _expm1_kernel(x):
    scale, p, mult = _exp_parts(x)
    return jnp.where(x == 0, x, (scale * p + (scale - 1.0 / mult)) * mult)  # where: expm1(-0) = -0


def _log1p_kernel(q):
    dt = q.dtype
    f = _EXP_FORMAT[dt]
    hi, lo = f["ln2"]
    # Near 0 (1 + q in [√½, √2)) log1p q = 2 atanh(q / (2 + q)) directly, exact in relative terms; elsewhere
    # w = 1 + q = 2ᵉ m, whose rounding costs at most half an ulp of a result of magnitude ≥ 0.34. (A rounding
    # correction (q - (w - 1))/w would not survive XLA's simplifier, which folds (1 + q) - 1 to q.)
    w = 1.0 + q
    bits = jax.lax.bitcast_convert_type(w, f["int"])
    e = (bits >> f["mant"]) - f["bias"]
    m = jax.lax.bitcast_convert_type((bits & ((1 << f["mant"]) - 1)) | (f["bias"] << f["mant"]), dt)
    upper = m > jnp.asarray(np.sqrt(2.0), dt)
    m = jnp.where(upper, 0.5 * m, m)
    e = (e + upper.astype(e.dtype)).astype(dt)
    near = (q > jnp.asarray(np.sqrt(0.5) - 1.0, dt)) & (q < jnp.asarray(np.sqrt(2.0) - 1.0, dt))
    s = jnp.where(near, q, m - 1.0) / jnp.where(near, 2.0 + q, m + 1.0)
    log_m = s * _horner(_log_coefficients(f["log_terms"]), s * s)
    out = jnp.where(near, log_m, e * jnp.asarray(hi, dt) + (e * jnp.asarray(lo, dt) + log_m))
    out = jnp.where(q > -1.0, out, jnp.where(q == -1.0, -jnp.inf, jnp.nan).astype(dt))
    return jnp.where(q == jnp.inf, jnp.asarray(jnp.inf, dt), out)


@jax.custom_jvp
def fast_exp(x: ArrayLike) -> jax.Array:
    """``exp x`` by :func:`_exp_parts` (float32/float64; results below the smallest normal number are 0)."""
    return _exp_kernel(_float(x))


@fast_exp.defjvp
def _fast_exp_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = fast_exp(x)
    return y, y * jnp.asarray(dx, y.dtype)


@jax.custom_jvp
def fast_expm1(x: ArrayLike) -> jax.Array:
    """``exp x - 1``, accurate near 0 (float32/float64)."""
    return _expm1_kernel(_float(x))


@fast_expm1.defjvp
def _fast_expm1_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    y = fast_expm1(x)
    return y, fast_exp(x) * jnp.asarray(dx, y.dtype)


@jax.custom_jvp
def fast_log1p(q: ArrayLike) -> jax.Array:
    """``log(1 + q)``, accurate near 0; -inf at -1, NaN below (float32/float64)."""
    return _log1p_kernel(_float(q))


@fast_log1p.defjvp
def _fast_log1p_jvp(primals, tangents):
    (q,), (dq,) = primals, tangents
    y = fast_log1p(q)
    return y, jnp.asarray(dq, y.dtype) / (1.0 + _float(q))


@jax.custom_jvp
def fast_softplus(z: ArrayLike) -> jax.Array:
    """``log(1 + exp z)`` as ``max(z, 0) + log1p(exp(-|z|))`` (:func:`fast_log1p`, XLA's ``exp``)."""
    z = _float(z)
    return jnp.maximum(z, 0.0) + _log1p_kernel(jnp.exp(-jnp.abs(z)))


@fast_softplus.defjvp
def _fast_softplus_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    y = fast_softplus(z)
    return y, _sigmoid_positive(z) * jnp.asarray(dz, y.dtype)


@jax.custom_jvp
def _tanh_positive(z):
    return jnp.tanh(z)


@_tanh_positive.defjvp
def _tanh_positive_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    y = jnp.tanh(z)
    # sech² z = 4e/(1+e)², e = exp(-2|z|): positive until e underflows; 1 - tanh² is 0 from |z| ≈ 19.
    e = jnp.exp(-2.0 * jnp.abs(z))
    return y, (4.0 * e / ((1.0 + e) * (1.0 + e))) * dz


@jax.custom_jvp
def _sigmoid_positive(z):
    # One tanh: XLA's CPU tanh is a short rational function, cheaper than exp and a division. Exact to an
    # ulp of 1 in absolute terms (what a blend weight needs); the tail below ~1e-16 rounds to 0.
    return 0.5 + 0.5 * jnp.tanh(0.5 * z)


@_sigmoid_positive.defjvp
def _sigmoid_positive_jvp(primals, tangents):
    (z,), (dz,) = primals, tangents
    t = jnp.exp(-jnp.abs(z))
    d = 1.0 / (1.0 + t)
    return _sigmoid_positive(z), (t * d * d) * dz  # σ(z)σ(-z), not σ(1 - σ), which rounds to 0


def _dispatch(name, fast, reference, doc):
    def fn(x):
        return fast(x) if fast_smooth_enabled() else reference(x)

    fn.__name__ = fn.__qualname__ = name
    fn.__doc__ = doc + " JAX's own function when the smooth switch is off."
    return fn


expm1 = _dispatch("expm1", fast_expm1, jnp.expm1, "``exp x - 1``: :func:`fast_expm1` (1.5-3x XLA's on a CPU).")
log1p = _dispatch("log1p", fast_log1p, jnp.log1p, "``log(1 + x)``: :func:`fast_log1p` (2-3x XLA's on a CPU).")
softplus = _dispatch("softplus", fast_softplus, jax.nn.softplus, "``log(1 + e^x)``: :func:`fast_softplus`.")
tanh = _dispatch(
    "tanh",
    _tanh_positive,
    jnp.tanh,
    "``tanh x``: XLA's tanh with the derivative ``4e/(1+e)²``, ``e = exp(-2|x|)``, positive far out.",
)
sigmoid = _dispatch(
    "sigmoid",
    _sigmoid_positive,
    jax.nn.sigmoid,
    "``1/(1 + e^{-x})`` as ``(1 + tanh(x/2))/2`` (cheaper on a CPU than XLA's logistic), with the "
    "derivative ``σ(x)σ(-x)``, positive far out.",
)


def fast_smooth_enabled() -> bool:
    """Whether the smooth surrogates use the fast kernels (read at trace time; default as :func:`fast_trig_enabled`)."""
    return _backend_default() if _SMOOTH_ENABLED is None else _SMOOTH_ENABLED


def switches() -> tuple:
    """``(fast_trig_enabled(), fast_smooth_enabled())``: what a compiled rollout depends on (its cache key)."""
    return fast_trig_enabled(), fast_smooth_enabled()


@contextlib.contextmanager
def switched(state: tuple) -> Iterator[None]:
    """Trace a block with the switches ``(trig, smooth)`` as :func:`switches` returned them."""
    with fast_trig(bool(state[0])), fast_smooth(bool(state[1])):
        yield


def set_fast_smooth(enabled: bool) -> None:
    """Switch the fast smooth kernels on or off for functions traced from now on."""
    global _SMOOTH_ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    _SMOOTH_ENABLED = enabled


@contextlib.contextmanager
def fast_smooth(enabled: bool) -> Iterator[None]:
    """``with fast_smooth(False): ...`` traces the block with JAX's own tanh, sigmoid, softplus, expm1, log1p."""
    global _SMOOTH_ENABLED
    if not isinstance(enabled, bool):
        raise ValueError(f"enabled must be True or False, got {enabled!r}")
    previous, _SMOOTH_ENABLED = _SMOOTH_ENABLED, enabled
    try:
        yield
    finally:
        _SMOOTH_ENABLED = previous


#: Largest number of columns :func:`matvec` unrolls.
_UNROLL_COLUMNS = 8


def matvec(A: ArrayLike, x: ArrayLike | tuple[jax.Array, ...]) -> jax.Array:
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
            acc = acc + A[:, j : j + 1] * x[j]
        return acc
    x = jnp.asarray(x)
    if A.ndim != 2 or x.ndim != 1 or A.shape[1] > _UNROLL_COLUMNS or A.shape[1] != x.shape[0]:
        return A @ x
    acc = A[:, 0] * x[0]
    for j in range(1, A.shape[1]):
        acc = acc + A[:, j] * x[j]
    return acc
