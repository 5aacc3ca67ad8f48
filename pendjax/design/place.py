"""Pole placement by Ackermann's formula, differentiable in the poles and the model."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import is_traced
from ..linear import ctrb
from ._checks import as_matrix, as_statespace

__all__ = ["poly_from_roots", "acker", "place", "PlacementAccuracyWarning", "placement_error"]


class PlacementAccuracyWarning(UserWarning):
    """The closed loop :func:`place` computed does not have the requested poles to the expected accuracy."""


def poly_from_roots(roots) -> jax.Array:
    """Monic polynomial coefficients ``[1, c_{n-1}, ..., c_0]`` of ``∏ (s - r_i)``.

    Built by repeated multiplication (no eigen-decomposition), so it is exact
    and smoothly differentiable in the roots even where roots repeat. Complex
    roots must come in conjugate pairs for the result to be real; the
    imaginary part (rounding only, then) is dropped.
    """
    roots = jnp.asarray(roots)
    coeffs = jnp.ones((1,), dtype=jnp.result_type(roots.dtype, jnp.complex64))
    for i in range(roots.shape[0]):
        coeffs = jnp.concatenate([coeffs, jnp.zeros(1, coeffs.dtype)]) - roots[i] * jnp.concatenate(
            [jnp.zeros(1, coeffs.dtype), coeffs]
        )
    return jnp.real(coeffs) if jnp.iscomplexobj(roots) else coeffs.real


def _check_pole_count(poles, n, name="poles"):
    """The count is a shape, known under ``jit`` too: checked always (a wrong count gives a wrong gain silently)."""
    shape = jnp.shape(poles)
    if len(shape) != 1 or shape[0] != n:
        raise ValueError(f"{name} must have {n} entries (one per state), got shape {tuple(shape)}")


def acker(A, B, poles) -> jax.Array:
    """Ackermann's formula ``K = e_nᵀ 𝒞⁻¹ α(A)`` for single-input ``(A, B)``; no value checks.

    Traceable, vmappable and differentiable in ``A``, ``B`` and ``poles``
    (see :func:`place` for the checked version). The number of poles is a
    shape and is checked even under ``jit``.

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, 1) or (n,)
    poles : array, shape (n,)
        Desired closed-loop eigenvalues of ``A - B K`` (real, or complex in
        conjugate pairs; repeats allowed).

    Returns
    -------
    K : array, shape (1, n)
        Gain for ``u = -K x``.

    Notes
    -----
    Concrete inputs run one jitted program, compiled once per shape and
    dtype (a few tenths of a second), where an eager run compiled each of its
    few dozen operations (issue 26); :func:`place` has always run this
    program. Inside a caller's ``jit`` it is inlined.
    """
    _check_pole_count(poles if is_traced(poles) else np.asarray(poles), np.shape(A)[0])
    if not is_traced(A, B, poles):
        # numpy, not jnp.asarray: that compiles a small program per shape on its first use.
        A, B, poles = (_concrete_array(M) for M in (A, B, poles))
    return _acker_jit(A, B, poles)


def _concrete_array(M):
    """``M`` as a numpy array in the dtype ``jnp.asarray`` would give it."""
    M = np.asarray(M)
    return M.astype(jax.dtypes.canonicalize_dtype(M.dtype), copy=False)


def _ackermann(A, B, poles):
    """Ackermann's formula, traceable (the body of :func:`acker`)."""
    A = jnp.asarray(A)
    n = A.shape[0]
    C = ctrb(A, jnp.reshape(jnp.asarray(B), (n, 1)))
    coeffs = poly_from_roots(poles).astype(A.dtype)
    # α(A) by Horner's rule.
    alpha = jnp.eye(n, dtype=A.dtype)
    for c in coeffs[1:]:
        alpha = alpha @ A + c * jnp.eye(n, dtype=A.dtype)
    # e_nᵀ 𝒞⁻¹ as a linear solve rather than an explicit inverse.
    row = jnp.linalg.solve(C.T, jnp.eye(n, dtype=A.dtype)[:, -1])
    return (row @ alpha)[None, :]


def _check_poles(poles, n, name="poles"):
    if isinstance(poles, (str, bytes)):
        raise ValueError(f"{name} must be an array of numbers, got {poles!r}")
    try:
        p = np.asarray(poles)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be an array of numbers: {err}") from None
    if p.dtype.kind not in "biufc":
        raise ValueError(f"{name} must be an array of numbers, got dtype {p.dtype}")
    _check_pole_count(p, n, name)
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p}")
    if np.iscomplexobj(p):
        complex_ones = p[np.abs(p.imag) > 0]
        for q in complex_ones:
            if np.sum(np.isclose(p, np.conj(q), rtol=1e-10, atol=1e-12)) != np.sum(
                np.isclose(p, q, rtol=1e-10, atol=1e-12)
            ):
                raise ValueError(f"{name}: complex pole {q} has no conjugate partner")


def placement_error(A, B, K, poles) -> float:
    """How far the closed loop ``A - BK`` is from the requested poles, as one relative number.

    The characteristic polynomial of ``A - BK`` (from its eigenvalues, in
    float64) against ``∏(s - p)``, coefficient by coefficient, in the time
    unit of the fastest pole (coefficient k divided by ``ω^k``,
    ``ω = max|p|``) and relative to the largest scaled coefficient. Unlike the
    eigenvalues themselves, the coefficients are well conditioned at
    repeated poles, so a correct gain scores about n·eps there too. Large
    gains make ``A - BK`` so non-normal that its eigenvalues move by far more
    than rounding: this measures what a float64 evaluation of the loop sees.
    """
    A, B, K = (np.asarray(M, dtype=float) for M in (A, B, K))
    p = np.asarray(poles)
    got = np.real(np.poly(np.linalg.eigvals(A - B.reshape(A.shape[0], -1) @ K.reshape(-1, A.shape[0]))))
    want = np.real(np.poly(p))
    w = float(np.max(np.abs(p))) if np.any(p != 0) else 1.0
    scale = w ** np.arange(len(want))
    return float(np.max(np.abs(got - want) / scale) / np.max(np.abs(want) / scale))


_PAIR_WORDS = dict(
    uncontrollable="(A, B) is not controllable: the controllability matrix has rank {rank} < {n}",
    ill="the controllability matrix is ill-conditioned (cond = {cond:.3g})",
)


def _place(A, B, poles, cond_warning, accuracy_warning, fn="place", words=_PAIR_WORDS, names=("A", "B")):
    nA, nB = names
    A = as_matrix(nA, A)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"{nA} must be square (n, n), got shape {A.shape}")
    n = A.shape[0]
    B = as_matrix(nB, B)
    if B.shape[0] != n:
        raise ValueError(f"{nB} must have shape ({n}, 1), got shape {B.shape}")
    if B.shape[1] != 1:
        raise ValueError(
            f"{fn} handles single-input systems ({nB} of shape ({n}, 1)); got {B.shape[1]} inputs: use lqr, "
            "or place_dyadic, for multi-input designs"
        )
    dt = jnp.result_type(A, B)
    A, B = A.astype(dt), B.astype(dt)
    if is_traced(poles):
        _check_pole_count(poles, n)
    else:
        _check_poles(poles, n)
    concrete = not is_traced(A, B)
    if concrete:
        # as_matrix gave numpy arrays: the controllability matrix in numpy, nothing to compile.
        s = np.linalg.svd(np.asarray(_ctrb_numpy(A, B), dtype=float), compute_uv=False)
        rank = int(np.sum(s > s[0] * n * np.finfo(float).eps))
        if rank < n:
            raise ValueError(f"{fn}: " + words["uncontrollable"].format(rank=rank, n=n))
        if s[0] / s[-1] > cond_warning:
            warnings.warn(
                f"{fn}: " + words["ill"].format(cond=s[0] / s[-1]) + "; the gain may be inaccurate",
                RuntimeWarning,
                stacklevel=3,
            )
    K = acker(A, B, poles)
    if concrete and not is_traced(poles, K):
        tol = max(1e-6, 1e4 * float(jnp.finfo(dt).eps)) if accuracy_warning is None else accuracy_warning
        err = placement_error(A, B, K, poles)
        if not err <= tol:
            warnings.warn(
                f"{fn}: the placed poles are inaccurate: the characteristic polynomial of the closed loop differs "
                f"from the requested one by {err:.2g} relative ({100 * err:.3g} %, coefficients in units of the "
                f"fastest pole), above {tol:.1g}; the gain (largest entry {float(np.max(np.abs(K))):.3g}) is too "
                f"ill-conditioned for {np.dtype(dt).name}: choose slower poles or rescale the model",
                PlacementAccuracyWarning,
                stacklevel=3,
            )
    return K


def place(A, B, poles=None, *, cond_warning: float = 1e12, accuracy_warning: float | None = None) -> jax.Array:
    """State-feedback gain placing the eigenvalues of ``A - B K`` at ``poles``.

    Single-input pole placement by Ackermann's formula. Unlike
    ``control.place`` it accepts repeated poles, and its gradient with respect
    to the poles is exact there (the characteristic polynomial is built from
    the poles by multiplication). ``place(sys, poles)`` takes a
    ``control.StateSpace``.

    Parameters
    ----------
    A : array, shape (n, n), or control.StateSpace
    B : array, shape (n, 1) or (n,)
    poles : array, shape (n,)
        Real, or complex in conjugate pairs.
    cond_warning : float
        Warn (RuntimeWarning) when the controllability matrix's condition
        number exceeds this.
    accuracy_warning : float, optional
        Warn (:class:`PlacementAccuracyWarning`) when
        :func:`placement_error` of the result exceeds this; default
        ``max(1e-6, 1e4 eps)`` of the dtype.

    Returns
    -------
    K : array, shape (1, n)
        Gain for ``u = -K x``.

    Raises
    ------
    ValueError
        If ``A`` is not square, ``B`` has more than one column, the number of
        poles is not ``n`` (also under ``jit``: it is a shape), a complex pole
        lacks its conjugate, or ``(A, B)`` is not controllable. Checks on
        values, and the accuracy check, are skipped under ``jit``.
    """
    sys = as_statespace(A, "place")
    if sys is not None:
        if poles is not None:
            raise TypeError("place(sys, poles) takes two arguments")
        A, B, poles = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float), B
    elif poles is None:
        raise TypeError("place needs the poles: place(A, B, poles) or place(sys, poles)")
    return _place(A, B, poles, cond_warning, accuracy_warning)


_acker_jit = jax.jit(_ackermann)


def _ctrb_numpy(A, B):
    """:func:`pendjax.ctrb` of numpy arrays, in numpy."""
    blocks = [np.asarray(B).reshape(A.shape[0], -1)]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.concatenate(blocks, axis=1)
