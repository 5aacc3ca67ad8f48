"""Lyapunov, Stein and algebraic Riccati equations in JAX, differentiable, on every backend.

Lyapunov and Stein equations
----------------------------
``lyapunov`` solves ``FᵀX + XF + E = 0`` (F stable) by the matrix-sign-function
iteration on ``[[Fᵀ, E], [0, -F]]``, whose sign is ``[[-I, 2X], [0, I]]``; the
block-triangular structure lets the iteration run on n×n matrices (one LU per
step). ``stein`` solves ``X = FᵀXF + E`` (F Schur-stable) by squared Smith
(doubling): ``X ← X + A_kᵀ X A_k``, ``A_k ← A_k²``. Both cost O(n³) per step
and O(n²) memory, use only LU factorisations and matrix products (no Schur
form, which JAX has on CPU only), and converge quadratically. A matrix that
is not stable gives NaN rather than a wrong answer.

Both are wrapped in :func:`jax.lax.custom_linear_solve`: the solution is
linear in ``E``, the operator ``X ↦ FᵀX + XF`` (or ``X - FᵀXF``) is given
explicitly, and the transposed solve is the same equation in ``Fᵀ``. So JAX
differentiates them in ``F`` and ``E`` (implicitly, never through the
iteration) and transposes them for reverse mode, which is what the Riccati
gradients below need.

Riccati equations
-----------------
``care`` and ``dare`` find the stabilising solution as the deflating
subspace of the equation's extended pencil, the one scipy's
``solve_continuous_are``/``solve_discrete_are`` build, with the input
eliminated by an orthogonal basis of the complement of ``[B; 0; R]``, so
``R⁻¹`` is never formed. That matters: with ``R = 1e-12`` or ``Q = 1e14 I``
the Hamiltonian ``[[A, -BR⁻¹Bᵀ], [-Q, -Aᵀ]]`` itself has lost P to rounding
(its sorted Schur form gives P to 50 %), while the pencil keeps it. The
subspace comes from the generalised matrix-sign-function iteration
``Z ← (Z/c + cLZ⁻¹L)/2`` (determinant scaling; L is never inverted); the
discrete pencil is Cayley-transformed first. Only LU and QR
factorisations, triangular solves and matrix products: no Schur form (CPU
only in JAX), no eigen-decomposition.

The problem is scaled before it is solved: a diagonal change of state
coordinates ``x = D x̃`` (powers of two, from Osborne balancing of the
Hamiltonian) and a factor σ that balances ``‖Q‖`` against ``‖BR⁻¹Bᵀ‖`` (the
LQR is invariant to ``(Q, R) → (Q, R)/σ``). Where the solution then still
has huge entries (a nearly uncontrollable mode: 1e19 beside 1), a second
pass rescales those states and solves again, and the pass whose ``(P, K)``
has the smaller backward error is kept. K is read from the subspace too
(``[I; P; -K]`` spans the extended pencil's stable subspace) rather than
computed as ``R⁻¹BᵀP``, which cancels to many digits for a tiny R.
Against 60-digit arithmetic on the presets with R = 1e-12, Q = 1e14 I or
B[3] = 1e-6, P comes out to 2e-8 or better and K to 1e-7 or better (where
python-control's K is off by up to 1e-4, and its P by up to 2 % for the
nearly uncontrollable mode).

The iteration is not differentiated: a ``custom_jvp`` gives the tangent of
the stabilising solution from the differentiated equation, a (discrete)
Lyapunov equation in the closed-loop matrix ``A_c = A - BK``::

    CARE:  A_cᵀ dP + dP A_c + (dA - dB K)ᵀ P + P (dA - dB K) + dQ + Kᵀ dR K = 0
    DARE:  dP = A_cᵀ dP A_c + (dA - dB K)ᵀ P A_c + A_cᵀ P (dA - dB K) + dQ + Kᵀ dR K

(the terms in dK vanish because K is optimal), and dK from the
differentiated gain equation. The tangent map is linear, and the
Lyapunov/Stein solves inside it are transposable, so reverse mode works too.

A cross weight ``N`` (cost ``2xᵀNu``) is removed first by the substitution
``u = v - R⁻¹Nᵀx``: ``A → A - BR⁻¹Nᵀ``, ``Q → Q - NR⁻¹Nᵀ``; the Riccati
solution is unchanged and ``K = R⁻¹(BᵀP + Nᵀ)`` (``(R + BᵀPB)⁻¹(BᵀPA + Nᵀ)``
in discrete time). Only the symmetric parts of ``Q`` and ``R`` enter.

The solver is written once against a small set of array operations
(:class:`_Ops`) and runs on JAX (traced: ``jit``, ``vmap``, ``grad``) or on
numpy (:func:`gain_numpy`, eagerly, for concrete inputs: a 4-state problem
in about a millisecond, where compiling the jitted solve takes seconds in a
fresh process).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import lu_factor, lu_solve
from jax.typing import ArrayLike

__all__ = [
    "care",
    "care_gain",
    "dare",
    "dare_gain",
    "lyapunov",
    "stein",
    "care_residual",
    "dare_residual",
    "care_newton",
]


# ---------------------------------------------------------------- the array operations, JAX's or numpy's


class _Ops:
    """The array operations the Riccati solver is written against: JAX's (:data:`JAX`) or numpy's (:data:`NUMPY`).

    The solver below is one algorithm on either. Under ``jit``, ``vmap`` and
    ``grad`` it runs on JAX, traced (``while_loop`` for the iterations). A
    call on concrete numbers runs the same steps in numpy: for the small
    problems of a pendulum (n = 4) that takes a millisecond, where compiling
    the jitted solve takes seconds in a fresh process (issue 26), and the
    result is the same to rounding (LAPACK underneath both).

    ``xp`` is the array module (``jax.numpy`` or ``numpy``: the code uses
    only functions they share); the rest are the operations they do not.
    """

    def __init__(self, xp, while_loop, fori_loop, inv_logdet, logdet, solve, solve_upper, inv, eigvals):
        self.xp = xp
        self.while_loop, self.fori_loop = while_loop, fori_loop
        self.inv_logdet, self.logdet = inv_logdet, logdet
        self.solve, self.solve_upper, self.inv, self.eigvals = solve, solve_upper, inv, eigvals


def _jax_inv_logdet(M):
    """Inverse and log|det| from one LU factorisation."""
    lu, piv = lu_factor(M)
    inv = lu_solve((lu, piv), jnp.eye(M.shape[0], dtype=M.dtype))
    return inv, jnp.sum(jnp.log(jnp.abs(jnp.diagonal(lu))))


def _jax_logdet(M):
    lu, _ = lu_factor(M)
    return jnp.sum(jnp.log(jnp.abs(jnp.diagonal(lu))))


JAX = _Ops(
    jnp,
    jax.lax.while_loop,
    jax.lax.fori_loop,
    _jax_inv_logdet,
    _jax_logdet,
    jnp.linalg.solve,
    lambda R, Y: jax.scipy.linalg.solve_triangular(R, Y, lower=False),
    jnp.linalg.inv,
    jnp.linalg.eigvals,
)


def _np_while_loop(cond, body, state):
    while cond(state):
        state = body(state)
    return state


def _np_fori_loop(lower, upper, body, state):
    for i in range(lower, upper):
        state = body(i, state)
    return state


def _np_nan(shape, dtype):
    return np.full(shape, np.nan, dtype)


# numpy raises LinAlgError for a singular (or non-finite) matrix where JAX returns non-finite numbers; these
# return those numbers too, so a failed solve is flagged by the same checks (residual, stability) either way.


def _np_inv(M):
    try:
        return np.linalg.inv(M)
    except np.linalg.LinAlgError:
        return _np_nan(M.shape, M.dtype)


def _np_logdet(M):
    return np.linalg.slogdet(M)[1].astype(M.dtype)


def _np_solve(M, Y):
    try:
        return np.linalg.solve(M, Y)
    except np.linalg.LinAlgError:
        return _np_nan(np.shape(Y), np.result_type(M, Y))


def _np_eigvals(M):
    complex_dtype = np.result_type(M.dtype, np.complex64)
    if not np.all(np.isfinite(M)):
        return _np_nan(M.shape[:1], complex_dtype)
    try:
        return np.linalg.eigvals(M).astype(complex_dtype)  # complex even when every eigenvalue is real, as JAX's
    except np.linalg.LinAlgError:
        return _np_nan(M.shape[:1], complex_dtype)


# A general LU solve of an upper triangular matrix pivots nowhere (its columns have nothing below the
# diagonal) and is back substitution, as solve_triangular is.
NUMPY = _Ops(
    np,
    _np_while_loop,
    _np_fori_loop,
    lambda M: (_np_inv(M), _np_logdet(M)),
    _np_logdet,
    _np_solve,
    _np_solve,
    _np_inv,
    _np_eigvals,
)


def _sym(M):
    return 0.5 * (M + M.T)


def _eps(x):
    return jnp.finfo(x.dtype).eps


def _l1(M, xp=jnp):
    return xp.sum(xp.abs(M))


def _converging(err, prev, k, tol, near, max_iter):
    """Keep iterating: not yet at ``tol``, not stalled at rounding level, within the budget.

    Quadratic convergence means that once the step is below ``near`` each
    step should shrink it a lot; a step that does not halve there is
    rounding noise, and more iterations only move the iterate around.
    """
    stalled = (err < near) & (err > 0.5 * prev)
    return (err > tol) & ~stalled & (k < max_iter)


# ---------------------------------------------------------------- Lyapunov and Stein


def _lyap_sign(F, E, max_iter=100):
    """``FᵀX + XF + E = 0`` by the sign function of ``[[Fᵀ, E], [0, -F]]``; NaN unless F is stable.

    With ``Z_k`` the (1,1) block the iteration reads
    ``Z ← (cZ + Z⁻¹/c)/2``, ``C ← (cC + Z⁻¹ C Z⁻ᵀ/c)/2`` (the (2,2) block
    stays ``-Z_kᵀ``); ``Z → sign(Fᵀ) = -I`` and ``C → 2X``.
    """
    n = F.shape[0]
    eps = _eps(F)
    tol, near = 10 * n * eps, jnp.sqrt(eps)
    inf = jnp.array(jnp.inf, F.dtype)

    def cond(s):
        *_, k, err, prev = s
        return _converging(err, prev, k, tol, near, max_iter)

    def body(s):
        Z, C, k, err, _ = s
        Zi, logdet = _jax_inv_logdet(Z)
        # Determinant scaling speeds up the first steps; near the limit it would only add rounding.
        c = jnp.where(err > 1e-2, jnp.exp(-logdet / n), 1.0).astype(F.dtype)
        Zn = 0.5 * (c * Z + Zi / c)
        Cn = 0.5 * (c * C + Zi @ C @ Zi.T / c)
        return Zn, Cn, k + 1, _l1(Zn - Z) / _l1(Zn), err

    Z, C, *_ = jax.lax.while_loop(cond, body, (F.T, E, 0, inf, inf))
    # An eigenvalue of F in the right half-plane leaves an eigenvalue +1 in Z; ‖Z + I‖ ≥ 2 then.
    stable = _l1(Z + jnp.eye(n, dtype=F.dtype)) < 0.5
    return jnp.where(stable, 0.5 * C, jnp.nan)


def _stein_doubling(F, E, max_iter=64):
    """``X = FᵀXF + E`` by squared Smith; NaN unless F is Schur-stable.

    After k steps ``X = Σ_{i<2^k} (Fᵀ)^i E F^i`` and the rest of the series
    is ``A_kᵀ X_∞ A_k`` with ``A_k = F^(2^k)``: negligible once
    ``‖A_k‖² < eps``, whatever E is.
    """
    eps = _eps(F)

    def cond(s):
        Ak, _, k = s
        return (jnp.sum(Ak * Ak) > eps * eps) & (k < max_iter)

    def body(s):
        Ak, X, k = s
        return Ak @ Ak, X + Ak.T @ X @ Ak, k + 1

    Ak, X, _ = jax.lax.while_loop(cond, body, (F, E, 0))
    converged = jnp.sum(Ak * Ak) <= eps * eps
    return jnp.where(converged & jnp.all(jnp.isfinite(X)), X, jnp.nan)


def _dtype_of(*arrays):
    dt = jnp.result_type(*arrays)
    return dt if jnp.issubdtype(dt, jnp.inexact) else jnp.result_type(float)


def lyapunov(F: ArrayLike, E: ArrayLike) -> jax.Array:
    """Solve ``Fᵀ X + X F + E = 0`` for X, with F stable (all eigenvalues in the open left half-plane).

    Matrix-sign-function iteration: O(n³) time and O(n²) memory, on any
    backend. Differentiable in ``F`` and ``E`` (forward and reverse mode,
    by the implicit function theorem) and vmappable.

    Parameters
    ----------
    F : array, shape (n, n)
        Stable. For an F that is not, the result is NaN (a flag that works
        under ``jit``), not a wrong solution.
    E : array, shape (n, n)

    Returns
    -------
    X : array, shape (n, n)
        Symmetric when E is. ``scipy.linalg.solve_continuous_lyapunov(Fᵀ, -E)``
        solves the same equation.
    """
    dt = _dtype_of(F, E)
    F, E = jnp.asarray(F, dt), jnp.asarray(E, dt)
    return jax.lax.custom_linear_solve(
        lambda X: F.T @ X + X @ F,
        -E,
        solve=lambda _, b: _lyap_sign(F, -b),
        # ⟨Y, FᵀX + XF⟩ = ⟨FY + YFᵀ, X⟩: the transpose is the same equation in Fᵀ.
        transpose_solve=lambda _, b: _lyap_sign(F.T, -b),
    )


def stein(F: ArrayLike, E: ArrayLike) -> jax.Array:
    """Solve ``X = Fᵀ X F + E`` for X, with F Schur-stable (spectral radius < 1).

    Squared Smith (doubling) iteration: O(n³ log) time, O(n²) memory, any
    backend; differentiable in ``F`` and ``E`` and vmappable, as
    :func:`lyapunov`. NaN when F is not Schur-stable.
    ``scipy.linalg.solve_discrete_lyapunov(Fᵀ, E)`` solves the same equation.
    """
    dt = _dtype_of(F, E)
    F, E = jnp.asarray(F, dt), jnp.asarray(E, dt)
    return jax.lax.custom_linear_solve(
        lambda X: X - F.T @ X @ F,
        E,
        solve=lambda _, b: _stein_doubling(F, b),
        transpose_solve=lambda _, b: _stein_doubling(F.T, b),
    )


# ---------------------------------------------------------------- scaling


def _balance(A, G, Q, sweeps=8, ops=JAX):
    """Diagonal state scaling ``d`` (powers of two) for the Hamiltonian ``[[A, -G], [-Q, -Aᵀ]]``.

    The change of coordinates ``x = D x̃`` maps the Hamiltonian by the
    symplectic similarity ``diag(D, D⁻¹)``: ``A → D⁻¹AD``, ``G → D⁻¹GD⁻¹``,
    ``Q → DQD``. Raising ``d_i`` by f divides what row i of the Hamiltonian
    holds off the diagonal (``A_ij``, ``G_ij``) by f and multiplies what
    column i holds (``A_ji``, ``Q_ji``) by f, so Osborne's rule
    ``f = √(row/column)`` balances them; the sweeps are simultaneous (one
    vectorised update each) and rounded to powers of two, so the scaling
    itself adds no rounding.
    """
    xp = ops.xp
    n = A.shape[0]
    off = 1.0 - xp.eye(n, dtype=A.dtype)
    absA, absG, absQ = xp.abs(A) * off, xp.abs(G), xp.abs(Q)
    tiny = jnp.finfo(A.dtype).tiny

    def sweep(_, logd):
        d = xp.exp2(logd)
        row = absA @ d / d + absG @ (1 / d) / d
        col = absA.T @ (1 / d) * d + absQ @ d * d
        ok = (row > tiny) & (col > tiny)
        f = xp.where(ok, xp.round(0.5 * xp.log2(xp.where(ok, row / col, 1.0))), 0.0)
        # Half steps: simultaneous full Osborne steps can overshoot and oscillate.
        return logd + xp.round(0.5 * f)

    logd = ops.fori_loop(0, sweeps, sweep, xp.zeros(n, A.dtype))
    return xp.exp2(xp.clip(logd, -60, 60))


def _unit_diagonal(P, xp=jnp):
    """Powers of two ``e`` with ``e_i² P_ii ≈ 1`` (1 where ``P_ii`` is not positive)."""
    dg = xp.diagonal(P)
    ok = xp.isfinite(dg) & (dg > 0)
    return xp.exp2(xp.where(ok, xp.clip(xp.round(-0.5 * xp.log2(xp.where(ok, dg, 1.0))), -60, 60), 0.0))


def _unscale(Ps, d, sigma):
    return _sym(sigma * Ps / (d[:, None] * d[None, :]))


# ---------------------------------------------------------------- the deflating subspace


def _pencil_sign(M, L, max_iter=100, ops=JAX):
    """``Z → L sign(L⁻¹M)`` by ``Z ← (Z/c + c L Z⁻¹ L)/2``, the generalised sign iteration (L never inverted).

    ``c = |det Z / det L|^(1/N)`` scales the early steps.
    """
    xp = ops.xp
    N = M.shape[0]
    eps = _eps(M)
    tol, near = 10 * N * eps, xp.sqrt(eps)
    inf = xp.array(xp.inf, M.dtype)
    logdet_L = ops.logdet(L)

    def cond(s):
        _, k, err, prev = s
        return _converging(err, prev, k, tol, near, max_iter)

    def body(s):
        Z, k, err, _ = s
        Zi, logdet = ops.inv_logdet(Z)
        c = xp.where(err > 1e-2, xp.exp((logdet - logdet_L) / N), 1.0).astype(M.dtype)
        Zn = 0.5 * (Z / c + c * (L @ Zi @ L))
        return Zn, k + 1, _l1(Zn - Z, xp) / _l1(Zn, xp), err

    return ops.while_loop(cond, body, (M, 0, inf, inf))[0]


def _stable_solution(M, L, n, ops=JAX):
    """P with ``[I; P]`` spanning the deflating subspace of ``(M, L)`` for the eigenvalues in Re < 0.

    ``sign(L⁻¹M) + I`` annihilates that subspace, so ``(Z + L)[I; P] = 0``
    with ``Z = L sign(L⁻¹M)``, solved for P by least squares through a QR
    factorisation. Not by an SVD-based solver: that one drops small singular
    values, and a solution with huge entries (a nearly uncontrollable mode)
    would come back truncated to a moderate, wrong one instead of a huge one
    that the next pass can rescale.
    """
    W = _pencil_sign(M, L, ops=ops) + L
    return _sym(_lstsq_qr(W[:, n:], -W[:, :n], ops))


def _extended_pencil(A, B, Q, R, discrete, xp=jnp):
    """The Riccati equation's extended pencil ``(MM, LL)`` (first 2n columns) and its input column ``[B; 0; R]``.

    Continuous: ``[[A, 0, B], [-Q, -Aᵀ, 0], [0, Bᵀ, R]] - λ diag(I, I, 0)``;
    discrete: ``[[A, 0, B], [-Q, I, 0], [0, 0, R]] - λ [[I, 0, 0], [0, Aᵀ, 0], [0, -Bᵀ, 0]]``,
    as scipy's ``solve_continuous_are`` / ``solve_discrete_are`` build them.
    """
    n, m = B.shape
    dt = A.dtype
    Z_nn, Z_nm, Z_mn = xp.zeros((n, n), dt), xp.zeros((n, m), dt), xp.zeros((m, n), dt)
    eye = xp.eye(n, dtype=dt)
    if discrete:
        MM = xp.block([[A, Z_nn], [-Q, eye], [Z_mn, Z_mn]])
        LL = xp.block([[eye, Z_nn], [Z_nn, A.T], [Z_mn, -B.T]])
    else:
        MM = xp.block([[A, Z_nn], [-Q, -A.T], [Z_mn, B.T]])
        LL = xp.block([[eye, Z_nn], [Z_nn, eye], [Z_mn, Z_mn]])
    return MM, LL, xp.concatenate([B, Z_nm, R], axis=0)


def _compressed_pencil(A, B, Q, R, discrete, xp=jnp):
    """The extended pencil with the input eliminated: a 2n×2n pencil ``(M, L)``, and what K needs.

    An orthogonal basis ``U₂`` of the complement of the input column
    ``[B; 0; R] = U₁R̃`` removes the input without forming ``R⁻¹``, so a
    cheap (tiny R) or expensive (huge Q) problem does not put ``BR⁻¹Bᵀ``
    next to ``A``: the Hamiltonian ``[[A, -BR⁻¹Bᵀ], [-Q, -Aᵀ]]`` loses the
    solution to rounding there even for a backward-stable eigensolver. The
    discrete pencil is then Cayley-transformed, ``(M - L, M + L)``, which
    maps the inside of the unit disk to the left half-plane. Returns
    ``(M', L'), (MM, LL, U₁, U₂, R̃)``.
    """
    m = B.shape[1]
    MM, LL, col = _extended_pencil(A, B, Q, R, discrete, xp)
    U, Rt = xp.linalg.qr(col, mode="complete")
    U1, U2 = U[:, :m], U[:, m:]
    M, L = U2.T @ MM, U2.T @ LL
    return ((M - L, M + L) if discrete else (M, L)), (MM, LL, U1, U2, Rt[:m])


def _gain_from_subspace(P, parts, ops=JAX):
    """The gain from the extended pencil's input rows, without the cancellation in ``R⁻¹BᵀP``.

    On the stable deflating subspace ``[I; P; -K]`` of the extended pencil,
    ``MM [I; P] + col (-K) = LL [I; P] T`` with T the closed-loop matrix.
    Projected on ``col = U₁R̃`` this gives ``K = R̃⁻¹U₁ᵀ(MM[I; P] - LL[I; P]T)``;
    T comes from the other rows, ``U₂ᵀMM[I; P] = U₂ᵀLL[I; P]T``. Where R is
    tiny, ``BᵀP`` is a difference of nearly equal numbers and ``R⁻¹BᵀP`` has
    lost digits in proportion; here K is carried by ``A - T`` instead.
    """
    MM, LL, U1, U2, Rt = parts
    n = P.shape[0]
    V = ops.xp.concatenate([ops.xp.eye(n, dtype=P.dtype), P], axis=0)
    MV, LV = MM @ V, LL @ V
    T = _lstsq_qr(U2.T @ LV, U2.T @ MV, ops)
    return ops.solve_upper(Rt, U1.T @ (MV - LV @ T))


def _lstsq_qr(M, Y, ops=JAX):
    """Least squares for a tall M of full column rank, by QR (no truncation of small singular values)."""
    Qf, Rf = ops.xp.linalg.qr(M)
    return ops.solve_upper(Rf, Qf.T @ Y)


def _scaled(A, B, Q, R, d, sigma):
    """The problem in coordinates ``x = D x̃`` with ``(Q, R) → (Q, R)/σ``: solution ``D P D / σ``."""
    return A * d[None, :] / d[:, None], B / d[:, None], Q * (d[:, None] * d[None, :]) / sigma, R / sigma


def _gain_form_error(A, B, Q, R, P, K, discrete, xp=jnp):
    """Backward error of ``(P, K)`` in the form that uses K: ``AᵀP + PA + Q - KᵀRK`` (``AᵀPA - P + Q - KᵀSK``).

    Unlike the residual through ``R⁻¹BᵀP`` this one sees an inaccurate K
    even where ``BᵀP`` cancels, so it can tell two candidate solutions apart.
    """
    norm = xp.linalg.norm
    if discrete:
        KSK = K.T @ (R + B.T @ P @ B) @ K
        res = A.T @ P @ A - P + Q - KSK
        scale = norm(Q) + (1 + norm(A) ** 2) * norm(P) + norm(KSK)
    else:
        KRK = K.T @ R @ K
        res = A.T @ P + P @ A + Q - KRK
        scale = norm(Q) + 2 * norm(A) * norm(P) + norm(KRK)
    r = norm(res) / xp.maximum(scale, jnp.finfo(P.dtype).tiny)
    return xp.where(xp.isfinite(r), r, xp.inf)


def _solve_scaled(A, B, Q, R, discrete, max_passes=2, ops=JAX):
    """Stabilising solution in scaled coordinates ``P̂ = D P D / σ``, its scaling ``(d, σ)``, and the gain K.

    Pass 1 scales by Osborne balancing and a σ that balances ``‖Q‖``
    against ``‖BR⁻¹Bᵀ‖``. A solution with huge entries there (a nearly
    uncontrollable mode makes them 1e19 beside 1) has an ill-conditioned
    basis ``[I; P̂]``, so a second pass shrinks those states' scale until the
    diagonal is about 1 and solves again. Shrinking is not always better: a
    stiff problem (tiny R) is solved best in pass 1's coordinates, and
    rescaled loses digits of K. So each pass is scored by the backward error
    of ``(P, K)`` in the original coordinates (:func:`_gain_form_error`) and
    the best is kept. A ``while_loop``, so that under ``vmap`` the second
    pass runs only if some member of the batch needs it.
    """
    xp = ops.xp
    n, m = B.shape
    G = _sym(B @ ops.solve(R, B.T))
    d0 = _balance(A, G, Q, ops=ops)
    qn = xp.linalg.norm(Q * (d0[:, None] * d0[None, :]))
    gn = xp.linalg.norm(G / (d0[:, None] * d0[None, :]))
    sigma = xp.where((qn > 0) & (gn > 0), xp.sqrt(qn / xp.where(gn > 0, gn, 1.0)), 1.0).astype(A.dtype)

    def cond(s):
        *_, k, again = s
        return again & (k < max_passes)

    def body(s):
        d, best, r_best, k, _ = s
        pencil, parts = _compressed_pencil(*_scaled(A, B, Q, R, d, sigma), discrete, xp)
        Ps = _stable_solution(*pencil, n, ops)
        # u = -K x = -K D⁻¹ x̃: the scaled gain times D⁻¹.
        K = _gain_from_subspace(Ps, parts, ops) / d[None, :]
        r = _gain_form_error(A, B, Q, R, _unscale(Ps, d, sigma), K, discrete, xp)
        better = r < r_best
        best = tuple(xp.where(better, new, old) for new, old in zip((Ps, d, K), best))
        # Shrink only, and only states with P̂_ii ≳ eps^(-3/8) (1e6 in float64, 400 in float32): below
        # that [I; P̂] is conditioned well enough for the precision.
        e = xp.minimum(_unit_diagonal(Ps, xp), 1.0)
        again = xp.all(xp.isfinite(Ps)) & (xp.min(e) <= _eps(Ps) ** 0.1875)
        return d * e, best, xp.where(better, r, r_best), k + 1, again

    nan = xp.array(xp.nan, A.dtype)
    init = (d0, (xp.full((n, n), nan), d0, xp.full((m, n), nan)), xp.array(xp.inf, A.dtype), 0, xp.array(True))
    Ps, d, K = ops.while_loop(cond, body, init)[1]
    return Ps, d, sigma, K


# ---------------------------------------------------------------- CARE


def _care_primal(A, B, Q, R):
    """Generalised sign function on the compressed pencil, in scaled coordinates."""
    Ps, d, sigma, K = _solve_scaled(A, B, Q, R, discrete=False)
    return _unscale(Ps, d, sigma), K


@jax.custom_jvp
def _care(A, B, Q, R):
    """``(P, K)``: the stabilising solution and its gain ``K = R⁻¹BᵀP`` (computed without cancellation)."""
    return _care_primal(A, B, Q, R)


@_care.defjvp
def _care_jvp(primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    P, K = _care(A, B, Q, R)
    Ac = A - B @ K
    dAK = dA - dB @ K
    E = dAK.T @ P + P @ dAK + dQ + K.T @ dR @ K
    dP = _sym(lyapunov(Ac, E))
    # R K = BᵀP differentiated.
    dK = jnp.linalg.solve(R, dB.T @ P + B.T @ dP - dR @ K)
    return (P, K), (dP, dK)


def _remove_cross_weight(A, B, Q, R, N, ops=JAX):
    """``u = v - R⁻¹Nᵀx`` turns the cost with ``2xᵀNu`` into one without; same Riccati solution."""
    RiNt = ops.solve(R, N.T)
    return A - B @ RiNt, Q - _sym(N @ RiNt)


def _prepare(A, B, Q, R, N, ops=JAX) -> tuple[Any, Any, Any, Any, Any]:  # arrays of ops.xp: JAX's or numpy's
    dt = _dtype_of(A, B, Q, R, *(() if N is None else (N,)))
    A, B, Q, R = (ops.xp.asarray(M, dt) for M in (A, B, Q, R))
    Q, R = _sym(Q), _sym(R)
    if N is not None:
        N = ops.xp.asarray(N, dt)
        A, Q = _remove_cross_weight(A, B, Q, R, N, ops)
    return A, B, Q, R, N


def care_gain(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: ArrayLike | None = None
) -> tuple[jax.Array, jax.Array]:
    """``(P, K)``: the stabilising CARE solution of :func:`care` and the LQR gain ``K = R⁻¹(BᵀP + Nᵀ)``.

    K is computed from the Riccati pencil's deflating subspace rather than
    from P, which keeps its digits where ``BᵀP`` cancels (tiny R, huge Q).
    Both are differentiable.
    """
    A, B, Q, R, N = _prepare(A, B, Q, R, N)
    P, K = _care(A, B, Q, R)
    return P, (K if N is None else K + jnp.linalg.solve(R, N.T))


def gain_numpy(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, N: np.ndarray | None = None, *, discrete: bool
) -> tuple[np.ndarray, np.ndarray]:
    """``(P, K)`` of :func:`care_gain` (or :func:`dare_gain` when ``discrete``), computed eagerly in numpy.

    The same algorithm step for step (:class:`_Ops`), for concrete numpy
    inputs of one float dtype (float32 or float64): nothing is traced or
    compiled, so a first call in a fresh process takes milliseconds rather
    than the seconds XLA needs to compile the solve. Not differentiable
    (numpy arrays); the functions with checks (:func:`~pendjax.design.lqr`,
    ``dlqr``, ``lqe``) take this path for concrete inputs and the jitted,
    differentiable one for traced inputs.
    """
    with np.errstate(all="ignore"):  # a failed solve gives NaN, as in JAX, and the caller's checks report it
        A, B, Q, R, N = _prepare(A, B, Q, R, N, NUMPY)
        Ps, d, sigma, K = _solve_scaled(A, B, Q, R, discrete, ops=NUMPY)
        P = _unscale(Ps, d, sigma)
        return P, (K if N is None else K + NUMPY.solve(R, N.T))


def care(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: ArrayLike | None = None) -> jax.Array:
    """Stabilising solution P of the continuous algebraic Riccati equation; no checks.

    ``AᵀP + PA - (PB + N) R⁻¹ (BᵀP + Nᵀ) + Q = 0``, the equation of
    ``control.care(A, B, Q, R, S=N)`` and of the LQR with cross weight N.

    Parameters
    ----------
    A : array, shape (n, n)
    B : array, shape (n, m)
    Q : array, shape (n, n)
        Symmetric positive semidefinite (only its symmetric part is used).
    R : array, shape (m, m)
        Symmetric positive definite (only its symmetric part is used).
    N : array, shape (n, m), optional
        Cross weight (default zero).

    Returns
    -------
    P : array, shape (n, n)
        Symmetric, in the dtype of the inputs (float32 in, float32 out).
        Differentiable in A, B, Q, R and N. If no stabilising solution
        exists (``(A, B)`` not stabilisable, or a mode on the imaginary axis
        that Q does not see) the result is meaningless (often NaN): check it
        with :func:`care_residual` or
        :func:`~pendjax.design.lqr_diagnostics` under ``jit``.
    """
    return care_gain(A, B, Q, R, N)[0]


def care_residual(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, P: ArrayLike, N: ArrayLike | None = None
) -> jax.Array:
    """Backward error of a CARE solution, ``‖Res‖ / (‖Q‖ + 2‖A‖‖P‖ + (‖P‖‖B‖ + ‖N‖)²‖R⁻¹‖)``.

    ``Res = AᵀP + PA - (PB + N)R⁻¹(BᵀP + Nᵀ) + Q`` (Frobenius norms, ``N = 0``
    by default). The denominator bounds the terms before they cancel, so the
    ratio is about n·eps for a solution exact to rounding however the
    problem is scaled; where ``R`` is tiny the quadratic term cancels to many
    digits (``BᵀP`` is small), and a residual relative to the cancelled
    ``‖PBR⁻¹BᵀP‖`` would call even the correctly rounded solution wrong.
    """
    return _care_residual(A, B, Q, R, P, N, JAX)


def _care_residual(A, B, Q, R, P, N, ops):
    xp = ops.xp
    dt = _dtype_of(A, B, Q, R, P)
    A, B, Q, R, P = (xp.asarray(M, dt) for M in (A, B, Q, R, P))
    Q, R = _sym(Q), _sym(R)
    PBN = P @ B if N is None else P @ B + xp.asarray(N, dt)
    res = A.T @ P + P @ A - PBN @ ops.solve(R, PBN.T) + Q
    nP = xp.linalg.norm(P)
    nBN = nP * xp.linalg.norm(B) + (0.0 if N is None else xp.linalg.norm(N))
    nRi = xp.linalg.norm(ops.inv(R))
    scale = xp.linalg.norm(Q) + 2 * xp.linalg.norm(A) * nP + nBN**2 * nRi
    return (xp.linalg.norm(res) / xp.maximum(scale, jnp.finfo(dt).tiny)).astype(dt)


def care_newton(
    A: jax.Array | np.ndarray,
    B: jax.Array | np.ndarray,
    Q: jax.Array | np.ndarray,
    R: jax.Array | np.ndarray,
    K0: ArrayLike,
    iterations: int = 30,
) -> jax.Array:
    """Newton–Kleinman iteration from a stabilising gain ``K0`` (differentiable by autodiff through the steps).

    Slower than :func:`care` and needs a stabilising start, but every step is
    plain linear algebra; useful as an independent check of the implicit
    gradient, and to warm-start from a known design. The steps run in a
    ``lax.scan``, so the number of iterations does not grow the program.
    """
    Q, R = _sym(Q), _sym(R)

    def step(K, _):
        P = _sym(lyapunov(A - B @ K, Q + K.T @ R @ K))
        return jnp.linalg.solve(R, B.T @ P), P

    _, Ps = jax.lax.scan(step, jnp.asarray(K0, A.dtype), None, length=iterations)
    return Ps[-1]


# ---------------------------------------------------------------- DARE


def _dare_primal(A, B, Q, R):
    """Generalised sign function on the Cayley-transformed compressed pencil, in scaled coordinates."""
    Ps, d, sigma, K = _solve_scaled(A, B, Q, R, discrete=True)
    return _unscale(Ps, d, sigma), K


@jax.custom_jvp
def _dare(A, B, Q, R):
    """``(P, K)``: the stabilising DARE solution and its gain ``K = (R + BᵀPB)⁻¹BᵀPA``."""
    return _dare_primal(A, B, Q, R)


@_dare.defjvp
def _dare_jvp(primals, tangents):
    A, B, Q, R = primals
    dA, dB, dQ, dR = tangents
    P, K = _dare(A, B, Q, R)
    Ac = A - B @ K
    dAK = dA - dB @ K
    E = dAK.T @ P @ Ac + Ac.T @ P @ dAK + dQ + K.T @ dR @ K
    dP = _sym(stein(Ac, E))
    # (R + BᵀPB) K = BᵀPA differentiated.
    S = R + B.T @ P @ B
    dS = dR + dB.T @ P @ B + B.T @ dP @ B + B.T @ P @ dB
    dK = jnp.linalg.solve(S, dB.T @ P @ A + B.T @ dP @ A + B.T @ P @ dA - dS @ K)
    return (P, K), (dP, dK)


def dare_gain(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: ArrayLike | None = None
) -> tuple[jax.Array, jax.Array]:
    """``(P, K)``: the stabilising DARE solution of :func:`dare` and the gain ``(R + BᵀPB)⁻¹(BᵀPA + Nᵀ)``.

    K is computed from the Riccati pencil's deflating subspace, as in
    :func:`care_gain`. Both are differentiable.
    """
    A, B, Q, R, N = _prepare(A, B, Q, R, N)
    P, K = _dare(A, B, Q, R)
    # u = v - R⁻¹Nᵀx with v = -K̃x: the gain of the original problem is K̃ + R⁻¹Nᵀ.
    return P, (K if N is None else K + jnp.linalg.solve(R, N.T))


def dare(A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, N: ArrayLike | None = None) -> jax.Array:
    """Stabilising solution P of the discrete algebraic Riccati equation; no checks.

    ``P = AᵀPA - (AᵀPB + N)(R + BᵀPB)⁻¹(BᵀPA + Nᵀ) + Q``, as
    ``control.dare(A, B, Q, R, S=N)``. Same conventions as :func:`care`;
    check the result with :func:`dare_residual`.
    """
    return dare_gain(A, B, Q, R, N)[0]


def dare_residual(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, P: ArrayLike, N: ArrayLike | None = None
) -> jax.Array:
    """Backward error of a DARE solution, as :func:`care_residual`.

    ``Res = AᵀPA - P - (AᵀPB + N)S⁻¹(BᵀPA + Nᵀ) + Q`` with ``S = R + BᵀPB``,
    against ``‖Q‖ + (1 + ‖A‖²)‖P‖ + (‖A‖‖P‖‖B‖ + ‖N‖)²‖S⁻¹‖``.
    """
    return _dare_residual(A, B, Q, R, P, N, JAX)


def _dare_residual(A, B, Q, R, P, N, ops):
    xp = ops.xp
    dt = _dtype_of(A, B, Q, R, P)
    A, B, Q, R, P = (xp.asarray(M, dt) for M in (A, B, Q, R, P))
    Q, R = _sym(Q), _sym(R)
    S = R + B.T @ P @ B
    BPA = B.T @ P @ A if N is None else B.T @ P @ A + xp.asarray(N, dt).T
    res = A.T @ P @ A - P - BPA.T @ ops.solve(S, BPA) + Q
    nP, nA = xp.linalg.norm(P), xp.linalg.norm(A)
    nBN = nA * nP * xp.linalg.norm(B) + (0.0 if N is None else xp.linalg.norm(N))
    scale = xp.linalg.norm(Q) + (1 + nA**2) * nP + nBN**2 * xp.linalg.norm(ops.inv(S))
    return (xp.linalg.norm(res) / xp.maximum(scale, jnp.finfo(dt).tiny)).astype(dt)
