"""Pole placement by Ackermann's formula, differentiable in the poles and the model."""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import is_traced
from ..linear import ctrb

__all__ = ["poly_from_roots", "acker", "place"]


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


def acker(A, B, poles) -> jax.Array:
    """Ackermann's formula ``K = e_nᵀ 𝒞⁻¹ α(A)`` for single-input ``(A, B)``; no checks.

    Traceable, vmappable and differentiable in ``A``, ``B`` and ``poles``
    (see :func:`place` for the checked version).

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
    """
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
    p = np.asarray(poles)
    if p.ndim != 1 or p.shape[0] != n:
        raise ValueError(f"{name} must have {n} entries (one per state), got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite, got {p}")
    if np.iscomplexobj(p):
        complex_ones = p[np.abs(p.imag) > 0]
        for q in complex_ones:
            if np.sum(np.isclose(p, np.conj(q), rtol=1e-10, atol=1e-12)) != np.sum(np.isclose(p, q, rtol=1e-10, atol=1e-12)):
                raise ValueError(f"{name}: complex pole {q} has no conjugate partner")


def place(A, B, poles, *, cond_warning: float = 1e12) -> jax.Array:
    """State-feedback gain placing the eigenvalues of ``A - B K`` at ``poles``.

    Single-input pole placement by Ackermann's formula. Unlike
    ``control.place`` it accepts repeated poles, and its gradient with respect
    to the poles is exact there (the characteristic polynomial is built from
    the poles by multiplication).

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, 1) or (n,)
    poles : array, shape (n,)
        Real, or complex in conjugate pairs.
    cond_warning : float
        Warn when the controllability matrix's condition number exceeds this.

    Returns
    -------
    K : array, shape (1, n)
        Gain for ``u = -K x``.

    Raises
    ------
    ValueError
        If ``A`` is not square, ``B`` has more than one column, the number of
        poles is not ``n``, a complex pole lacks its conjugate, or ``(A, B)``
        is not controllable. Checks on values are skipped under ``jit``.
    """
    A = jnp.asarray(A)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square (n, n), got shape {A.shape}")
    n = A.shape[0]
    B = jnp.asarray(B)
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must have shape ({n}, 1), got shape {B.shape}")
    if B.shape[1] != 1:
        raise ValueError(
            f"place handles single-input systems (B of shape ({n}, 1)); got {B.shape[1]} inputs: use lqr for multi-input designs"
        )
    if not is_traced(poles):
        _check_poles(poles, n)
    if not is_traced(A, B):
        s = np.linalg.svd(np.asarray(ctrb(A, B)), compute_uv=False)
        rank = int(np.sum(s > s[0] * n * np.finfo(float).eps))
        if rank < n:
            raise ValueError(f"(A, B) is not controllable: the controllability matrix has rank {rank} < {n}")
        if s[0] / s[-1] > cond_warning:
            warnings.warn(
                f"place: the controllability matrix is ill-conditioned (cond = {s[0] / s[-1]:.3g}); the gain may be inaccurate",
                RuntimeWarning,
                stacklevel=2,
            )
    return _acker_jit(A, B, jnp.asarray(poles))


_acker_jit = jax.jit(acker)
