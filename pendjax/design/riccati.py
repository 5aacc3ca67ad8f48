"""Algebraic Riccati equations in JAX, with gradients by the implicit function theorem.

``care`` solves ``AᵀP + PA - PBR⁻¹BᵀP + Q = 0`` by the matrix-sign-function
iteration on the Hamiltonian (determinant scaling) followed by two
Newton–Kleinman steps that polish the solution to rounding level. ``dare``
solves ``P = AᵀPA - AᵀPB(R + BᵀPB)⁻¹BᵀPA + Q`` by the structure-preserving
doubling algorithm followed by one Hewer (Newton) step.

Neither iteration is differentiated: a ``custom_jvp`` gives the tangent of
the stabilising solution from the differentiated equation, a (discrete)
Lyapunov equation in the closed-loop matrix ``A_c = A - BK``::

    CARE:  A_cᵀ dP + dP A_c + (dA - dB K)ᵀ P + P (dA - dB K) + dQ + Kᵀ dR K = 0
    DARE:  dP = A_cᵀ dP A_c + (dA - dB K)ᵀ P A_c + A_cᵀ P (dA - dB K) + dQ + Kᵀ dR K

(the terms in dK vanish because K is optimal). The tangent map is linear, so
JAX transposes it for reverse mode. Lyapunov equations are solved through
their Kronecker form, which suits the small state dimensions of pendulum
models (n ≤ 10 or so) and works on any backend.

Only the symmetric parts of ``Q`` and ``R`` enter.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp

__all__ = [
    "care", "dare", "lyapunov", "stein", "care_residual", "dare_residual", "care_newton",
]


def _sym(M):
    return 0.5 * (M + M.T)


def lyapunov(F, E):
    """Solve ``Fᵀ X + X F + E = 0`` for X (Kronecker form; F stable for a unique solution)."""
    n = F.shape[0]
    eye = jnp.eye(n, dtype=F.dtype)
    L = jnp.kron(F.T, eye) + jnp.kron(eye, F.T)
    return jnp.linalg.solve(L, -E.reshape(-1)).reshape(n, n)


def stein(F, E):
    """Solve ``X = Fᵀ X F + E`` for X (Kronecker form; F Schur-stable for a unique solution)."""
    n = F.shape[0]
    L = jnp.eye(n * n, dtype=F.dtype) - jnp.kron(F.T, F.T)
    return jnp.linalg.solve(L, E.reshape(-1)).reshape(n, n)


def _sign(H, max_iter=100, tol=None):
    """Matrix sign function by the Newton iteration with determinant scaling."""
    m = H.shape[0]
    tol = 10 * m * jnp.finfo(H.dtype).eps if tol is None else tol

    def cond(state):
        _, k, err = state
        return (err > tol) & (k < max_iter)

    def body(state):
        Z, k, _ = state
        Zi = jnp.linalg.inv(Z)
        _, logdet = jnp.linalg.slogdet(Z)
        c = jnp.exp(-logdet / m)
        # Scaling speeds up the first iterations; near convergence c → 1 anyway.
        Zn = 0.5 * (c * Z + Zi / c)
        err = jnp.sum(jnp.abs(Zn - Z)) / jnp.sum(jnp.abs(Zn))
        return Zn, k + 1, err

    Z, _, _ = jax.lax.while_loop(cond, body, (H, 0, jnp.array(jnp.inf, H.dtype)))
    return Z


def _newton_kleinman_step(A, B, Q, R, P):
    K = jnp.linalg.solve(R, B.T @ P)
    Ac = A - B @ K
    return _sym(lyapunov(Ac, Q + K.T @ R @ K))


def _care_primal(A, B, Q, R):
    n = A.shape[0]
    G = B @ jnp.linalg.solve(R, B.T)
    H = jnp.block([[A, -G], [-Q, -A.T]])
    W = _sign(H)
    eye = jnp.eye(n, dtype=A.dtype)
    # The stable invariant subspace [I; P] spans the null space of W + I.
    M = jnp.concatenate([W[:n, n:], W[n:, n:] + eye], axis=0)
    N = -jnp.concatenate([W[:n, :n] + eye, W[n:, :n]], axis=0)
    P = _sym(jnp.linalg.lstsq(M, N)[0])
    for _ in range(2):
        P = _newton_kleinman_step(A, B, Q, R, P)
    return P


@jax.custom_jvp
def _care(A, B, Q, R):
    return _care_primal(A, B, Q, R)


@_care.defjvp
def _care_jvp(primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    P = _care(A, B, Q, R)
    K = jnp.linalg.solve(R, B.T @ P)
    Ac = A - B @ K
    dAK = dA - dB @ K
    E = dAK.T @ P + P @ dAK + dQ + K.T @ dR @ K
    return P, lyapunov(Ac, E)


def care(A, B, Q, R):
    """Stabilising solution P of the continuous algebraic Riccati equation; no checks.

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, m)
    Q : array, shape (n, n)
        Symmetric positive semidefinite (only its symmetric part is used).
    R : array, shape (m, m)
        Symmetric positive definite (only its symmetric part is used).

    Returns
    -------
    P : array, shape (n, n)
        Symmetric. If ``(A, B)`` is not stabilisable or the Hamiltonian has
        imaginary-axis eigenvalues, the result is meaningless (often NaN):
        check it with :func:`care_residual` under ``jit``.
    """
    return _care(A, B, _sym(Q), _sym(R))


def care_residual(A, B, Q, R, P):
    """Relative residual ``‖AᵀP + PA - PBR⁻¹BᵀP + Q‖ / (‖Q‖ + 2‖A‖‖P‖ + ‖PBR⁻¹BᵀP‖)`` (Frobenius)."""
    Q, R = _sym(Q), _sym(R)
    G = P @ B @ jnp.linalg.solve(R, B.T @ P)
    res = A.T @ P + P @ A - G + Q
    scale = jnp.linalg.norm(Q) + 2 * jnp.linalg.norm(A) * jnp.linalg.norm(P) + jnp.linalg.norm(G)
    return jnp.linalg.norm(res) / jnp.maximum(scale, jnp.finfo(P.dtype).tiny)


def care_newton(A, B, Q, R, K0, iterations: int = 30):
    """Newton–Kleinman iteration from a stabilising gain ``K0``, unrolled (differentiable by autodiff).

    Slower than :func:`care` and needs a stabilising start, but every step is
    plain linear algebra; useful as an independent check of the implicit
    gradient, and to warm-start from a known design.
    """
    Q, R = _sym(Q), _sym(R)
    K = K0
    P = None
    for _ in range(iterations):
        Ac = A - B @ K
        P = _sym(lyapunov(Ac, Q + K.T @ R @ K))
        K = jnp.linalg.solve(R, B.T @ P)
    return P


def _dare_primal(A, B, Q, R, max_iter=100):
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    G0 = B @ jnp.linalg.solve(R, B.T)
    tol = 10 * n * jnp.finfo(A.dtype).eps

    def cond(state):
        *_, k, err = state
        return (err > tol) & (k < max_iter)

    def body(state):
        Ak, Gk, Hk, k, _ = state
        W = jnp.linalg.inv(eye + Gk @ Hk)
        A_next = Ak @ W @ Ak
        G_next = Gk + Ak @ W @ Gk @ Ak.T
        H_next = Hk + Ak.T @ Hk @ W @ Ak
        err = jnp.sum(jnp.abs(H_next - Hk)) / jnp.sum(jnp.abs(H_next))
        return A_next, _sym(G_next), _sym(H_next), k + 1, err

    *_, P, _, _ = jax.lax.while_loop(cond, body, (A, _sym(G0), Q, 0, jnp.array(jnp.inf, A.dtype)))
    # One Hewer (Newton) step polishes the doubling result.
    K = jnp.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    Ac = A - B @ K
    return _sym(stein(Ac, Q + K.T @ R @ K))


@jax.custom_jvp
def _dare(A, B, Q, R):
    return _dare_primal(A, B, Q, R)


@_dare.defjvp
def _dare_jvp(primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    P = _dare(A, B, Q, R)
    K = jnp.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    Ac = A - B @ K
    dAK = dA - dB @ K
    E = dAK.T @ P @ Ac + Ac.T @ P @ dAK + dQ + K.T @ dR @ K
    return P, stein(Ac, E)


def dare(A, B, Q, R):
    """Stabilising solution P of the discrete algebraic Riccati equation; no checks.

    Same conventions as :func:`care`; check the result with :func:`dare_residual`.
    """
    return _dare(A, B, _sym(Q), _sym(R))


def dare_residual(A, B, Q, R, P):
    """Relative residual of the DARE (Frobenius), as :func:`care_residual`."""
    Q, R = _sym(Q), _sym(R)
    S = R + B.T @ P @ B
    G = A.T @ P @ B @ jnp.linalg.solve(S, B.T @ P @ A)
    res = A.T @ P @ A - P - G + Q
    scale = jnp.linalg.norm(Q) + jnp.linalg.norm(A) ** 2 * jnp.linalg.norm(P) + jnp.linalg.norm(P) + jnp.linalg.norm(G)
    return jnp.linalg.norm(res) / jnp.maximum(scale, jnp.finfo(P.dtype).tiny)
