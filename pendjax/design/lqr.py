"""LQR, discrete LQR and the Kalman (LQE) gain, differentiable, with python-control's conventions."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._pytree import is_traced
from ._checks import as_matrix, check_square, check_stabilizable, check_symmetric_definite
from .riccati import care, care_residual, dare, dare_residual

__all__ = ["LQRResult", "Diagnostics", "lqr", "dlqr", "lqe", "lqr_diagnostics", "dlqr_diagnostics"]


class LQRResult(NamedTuple):
    """``(K, P, E)`` as python-control returns them: gain, Riccati solution, closed-loop eigenvalues."""

    K: jax.Array
    P: jax.Array
    E: jax.Array


class Diagnostics(NamedTuple):
    """Checks of a Riccati solve that work under ``jit``/``vmap``.

    Attributes
    ----------
    residual : relative Riccati residual (about 1e-15 for a good solve)
    max_real_eig : largest real part (continuous) or modulus (discrete) of
        the closed-loop eigenvalues; stable when < 0 (< 1)
    ok : residual < 1e-8, finite, and closed loop stable
    """

    residual: jax.Array
    max_real_eig: jax.Array
    ok: jax.Array


def _checked(A, B, Q, R, discrete, names=("A", "B", "Q", "R")):
    nA, nB, nQ, nR = names
    A = as_matrix(nA, A)
    check_square(nA, A)
    n = A.shape[0]
    B = as_matrix(nB, B, (n, None))
    m = B.shape[1]
    Q = as_matrix(nQ, Q, (n, n))
    R = as_matrix(nR, R, (m, m))
    check_symmetric_definite(nR, R, positive=True)
    check_symmetric_definite(nQ, Q, positive=False)
    check_stabilizable(A, B, discrete, what=f"({nA}, {nB})")
    return A, B, Q, R


def _closed_loop(A, B, K):
    return jnp.linalg.eigvals(A - B @ K)


def _verify(diag, what):
    """Eager calls raise on a failed solve; traced calls leave it to the diagnostics."""
    if not is_traced(diag.ok) and not bool(diag.ok):
        raise ValueError(
            f"{what}: no stabilising solution found (residual {float(diag.residual):.2g}, "
            f"closed-loop max {float(diag.max_real_eig):.3g}); the Hamiltonian may have "
            "eigenvalues on the stability boundary (an undetectable (Q, A) mode there)"
        )


def lqr(A, B, Q, R) -> LQRResult:
    """Continuous-time LQR: ``u = -K x`` minimising ``∫ xᵀQx + uᵀRu dt``.

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, m)
    Q : array, shape (n, n), symmetric positive semidefinite
    R : array, shape (m, m), symmetric positive definite

    Returns
    -------
    LQRResult
        ``K`` (m, n), ``P`` (n, n), ``E`` (n,) complex, as ``control.lqr``.
        Differentiable in A, B, Q and R (implicit function theorem) and
        vmappable over any of them.

    Raises
    ------
    ValueError
        For non-finite entries, wrong shapes, R not symmetric positive
        definite, Q not symmetric positive semidefinite, an unstabilisable
        pair, or a failed solve, each naming the argument. Under ``jit`` these
        value checks cannot run: use :func:`lqr_diagnostics`.
    """
    A, B, Q, R = _checked(A, B, Q, R, discrete=False)
    result, diag = _lqr_core(A, B, Q, R)
    _verify(diag, "lqr")
    return result


@jax.jit
def _lqr_core(A, B, Q, R):
    P = care(A, B, Q, R)
    K = jnp.linalg.solve(0.5 * (R + R.T), B.T @ P)
    return LQRResult(K, P, _closed_loop(A, B, K)), lqr_diagnostics(A, B, Q, R, P)


def lqr_diagnostics(A, B, Q, R, P) -> Diagnostics:
    """Residual and closed-loop stability of a CARE solution (jit-safe)."""
    K = jnp.linalg.solve(0.5 * (R + R.T), B.T @ P)
    res = care_residual(A, B, Q, R, P)
    worst = jnp.max(jnp.real(_closed_loop(A, B, K)))
    ok = jnp.isfinite(res) & (res < 1e-8) & (worst < 0)
    return Diagnostics(res, worst, ok)


def dlqr(A, B, Q, R) -> LQRResult:
    """Discrete-time LQR: ``u_k = -K x_k`` minimising ``Σ x_kᵀQx_k + u_kᵀRu_k``.

    As :func:`lqr`, for ``x_{k+1} = A x_k + B u_k``;
    ``K = (R + BᵀPB)⁻¹ BᵀPA`` and ``E`` the eigenvalues of ``A - BK``.
    """
    A, B, Q, R = _checked(A, B, Q, R, discrete=True)
    result, diag = _dlqr_core(A, B, Q, R)
    _verify(diag, "dlqr")
    return result


@jax.jit
def _dlqr_core(A, B, Q, R):
    P = dare(A, B, Q, R)
    K = jnp.linalg.solve(0.5 * (R + R.T) + B.T @ P @ B, B.T @ P @ A)
    return LQRResult(K, P, _closed_loop(A, B, K)), dlqr_diagnostics(A, B, Q, R, P)


def dlqr_diagnostics(A, B, Q, R, P) -> Diagnostics:
    """Residual and closed-loop stability (spectral radius < 1) of a DARE solution (jit-safe)."""
    K = jnp.linalg.solve(0.5 * (R + R.T) + B.T @ P @ B, B.T @ P @ A)
    res = dare_residual(A, B, Q, R, P)
    radius = jnp.max(jnp.abs(_closed_loop(A, B, K)))
    ok = jnp.isfinite(res) & (res < 1e-8) & (radius < 1)
    return Diagnostics(res, radius, ok)


def lqe(A, G, C, QN, RN) -> LQRResult:
    """Kalman–Bucy (LQE) gain by duality, as ``control.lqe(A, G, C, QN, RN)``.

    For ``ẋ = Ax + Bu + Gw``, ``y = Cx + v`` with noise intensities ``QN``
    (of w) and ``RN`` (of v): ``L = P Cᵀ RN⁻¹`` where P solves the filter
    Riccati equation, i.e. the LQR of ``(Aᵀ, Cᵀ, G QN Gᵀ, RN)``.

    Returns
    -------
    LQRResult
        ``L`` (n, p) in the ``K`` slot, ``P`` (n, n), and the eigenvalues of
        ``A - L C`` in ``E``.
    """
    A = as_matrix("A", A)
    check_square("A", A)
    n = A.shape[0]
    G = as_matrix("G", G, (n, None))
    C = jnp.atleast_2d(as_matrix("C", jnp.atleast_2d(jnp.asarray(C)), (None, n)))
    QN = as_matrix("QN", QN, (G.shape[1], G.shape[1]))
    check_symmetric_definite("QN", QN, positive=False)
    dual = lqr(A.T, C.T, G @ QN @ G.T, RN)
    return LQRResult(dual.K.T, dual.P, dual.E)
