"""LQR, discrete LQR and the Kalman (LQE) gain, differentiable, with python-control's conventions.

Each function takes matrices or a ``control.StateSpace`` as python-control's
own functions do (``lqr(A, B, Q, R[, N])`` or ``lqr(sys, Q, R[, N])``, and so
on), checks its arguments at the Python boundary, solves, and checks the
solution: an eager call raises ``ValueError`` naming the reason a problem
has no stabilising solution (an unstabilisable pair, a mode on the
stability boundary that the weight does not see); under ``jit``/``vmap`` the
same facts are flags (:func:`lqr_diagnostics`).

Concrete inputs are solved eagerly in numpy by the same algorithm
(:func:`~pendjax.design.riccati.gain_numpy`), so that a first call in a
fresh process costs milliseconds, not the seconds XLA takes to compile the
solve; traced inputs (inside ``jit``, ``vmap``, ``grad``) take the jitted,
differentiable solve. The two agree to rounding (tests/test_design.py).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import is_traced
from ._checks import (
    as_matrix,
    as_statespace,
    check_joint_weight,
    check_square,
    check_symmetric_definite,
    common_dtype,
    is_discrete,
    needs_stabilising,
    on_boundary,
    weakest_mode,
)
from .riccati import JAX, NUMPY, _care_residual, _dare_residual, care_gain, dare_gain, gain_numpy

__all__ = ["LQRResult", "RiccatiDiagnostics", "lqr", "dlqr", "lqe", "lqr_diagnostics", "dlqr_diagnostics"]


class LQRResult(NamedTuple):
    """``(K, P, E)`` as python-control returns them: gain, Riccati solution, closed-loop eigenvalues."""

    K: jax.Array
    P: jax.Array
    E: jax.Array


class RiccatiDiagnostics(NamedTuple):
    """Checks of a Riccati solve that work under ``jit``/``vmap``.

    Attributes
    ----------
    residual : relative Riccati residual (about n·eps of the dtype for a good solve)
    max_real_eig : largest real part (continuous) or modulus (discrete) of
        the closed-loop eigenvalues; stable when < 0 (< 1)
    ok : residual (a backward error) below ``√eps`` of the dtype (1.5e-8 in
        float64, 3.5e-4 in float32), finite, and closed loop stable by more
        than rounding (``100 n eps max|λ|``)
    """

    residual: jax.Array
    max_real_eig: jax.Array
    ok: jax.Array


def residual_tolerance(dtype) -> float:
    """Largest relative Riccati residual :class:`RiccatiDiagnostics` accepts: ``√eps`` of ``dtype``.

    A good solve leaves a residual of a few n·eps; a failed one (no
    stabilising solution, or a solve that did not converge) leaves one of
    order 1 or NaN, so the square root of the unit roundoff separates them in
    either precision.
    """
    return float(np.sqrt(np.finfo(dtype).eps))


# Wording of the messages: LQR speaks of (A, B) and Q; the Kalman filter, solved as the
# dual LQR of (Aᵀ, Cᵀ, G QN Gᵀ, RN), must speak of (A, C) and of the process noise.
_LQR_WORDS = dict(
    unstabilizable="(A, B) is not stabilizable: the mode of A at {lam:.4g} {where} can't be moved by the input B",
    boundary="(Q, A) is not detectable on the stability boundary: the mode of A at {lam:.4g} {where} is not "
    "seen by {weight}, so the Hamiltonian has eigenvalues there and no stabilising solution exists "
    "(weight that mode in Q)",
    weight="Q",
    weight_with_N="Q - N R⁻¹ Nᵀ",
)
_LQE_WORDS = dict(
    unstabilizable="(A, C) is not detectable: the mode of A at {lam:.4g} {where} is not seen by the output C",
    boundary="the process noise G QN Gᵀ does not excite the mode of A at {lam:.4g} {where} ((A, G) is not "
    "stabilizable there), so the filter Riccati equation has eigenvalues on the stability boundary and "
    "no stabilising solution exists",
    weight="G QN Gᵀ",
    weight_with_N="G QN Gᵀ",
)


def _gain(B, R, P, N):
    BPN = B.T @ P if N is None else B.T @ P + N.T
    return jnp.linalg.solve(0.5 * (R + R.T), BPN)


def _dgain(A, B, R, P, N):
    BPA = B.T @ P @ A if N is None else B.T @ P @ A + N.T
    return jnp.linalg.solve(0.5 * (R + R.T) + B.T @ P @ B, BPA)


def lqr_diagnostics(A, B, Q, R, P, N=None) -> RiccatiDiagnostics:
    """Residual and closed-loop stability of a CARE solution (jit-safe); tolerance scaled to P's dtype."""
    return _diagnose_care(A, B, Q, R, P, N, _gain(B, R, P, N))


def _margin(eigs, xp=jnp):
    """Rounding level of the closed-loop eigenvalues: a pole closer than this to the boundary is on it."""
    return 100 * eigs.shape[0] * jnp.finfo(eigs.real.dtype).eps * xp.maximum(1.0, xp.max(xp.abs(eigs)))


def _diagnose_care(A, B, Q, R, P, N, K, eigs=None, ops=JAX):
    xp = ops.xp
    res = _care_residual(A, B, Q, R, P, N, ops)
    eigs = ops.eigvals(A - B @ K) if eigs is None else eigs
    worst = xp.max(xp.real(eigs))
    ok = xp.isfinite(res) & (res < residual_tolerance(res.dtype)) & (worst < -_margin(eigs, xp))
    return RiccatiDiagnostics(res, worst, ok)


def dlqr_diagnostics(A, B, Q, R, P, N=None) -> RiccatiDiagnostics:
    """Residual and closed-loop stability (spectral radius < 1) of a DARE solution (jit-safe)."""
    return _diagnose_dare(A, B, Q, R, P, N, _dgain(A, B, R, P, N))


def _diagnose_dare(A, B, Q, R, P, N, K, eigs=None, ops=JAX):
    xp = ops.xp
    res = _dare_residual(A, B, Q, R, P, N, ops)
    eigs = ops.eigvals(A - B @ K) if eigs is None else eigs
    radius = xp.max(xp.abs(eigs))
    ok = xp.isfinite(res) & (res < residual_tolerance(res.dtype)) & (radius < 1 - _margin(eigs, xp))
    return RiccatiDiagnostics(res, radius, ok)


def _closed_loop(A, B, K):
    return jnp.linalg.eigvals(A - B @ K)


@jax.jit
def _lqr_core(A, B, Q, R, N):
    P, K = care_gain(A, B, Q, R, N)
    E = _closed_loop(A, B, K)
    return LQRResult(K, P, E), _diagnose_care(A, B, Q, R, P, N, K, E)


@jax.jit
def _dlqr_core(A, B, Q, R, N):
    P, K = dare_gain(A, B, Q, R, N)
    E = _closed_loop(A, B, K)
    return LQRResult(K, P, E), _diagnose_dare(A, B, Q, R, P, N, K, E)


def _checked(A, B, Q, R, N, names=("A", "B", "Q", "R", "N"), check_Q=True):
    nA, nB, nQ, nR, nN = names
    A = as_matrix(nA, A)
    check_square(nA, A)
    n = A.shape[0]
    B = as_matrix(nB, B, (n, None))
    m = B.shape[1]
    Q = as_matrix(nQ, Q, (n, n))
    R = as_matrix(nR, R, (m, m))
    if N is not None:
        N = as_matrix(nN, N, (n, m))
    check_symmetric_definite(nR, R, positive=True)
    if check_Q:
        check_symmetric_definite(nQ, Q, positive=False)
    check_joint_weight(Q, R, N, (nQ, nR, nN))
    if N is None:
        A, B, Q, R = common_dtype(A, B, Q, R)
    else:
        A, B, Q, R, N = common_dtype(A, B, Q, R, N)
    return A, B, Q, R, N


def _explain_failure(fn, A, B, Q, R, N, discrete, diag, words):
    """Why an eager solve failed, from the inputs (numpy): the first reason that holds, or the numbers."""
    A, B, Q, R = (np.asarray(M, dtype=float) for M in (A, B, Q, R))
    if N is not None:
        N = np.asarray(N, dtype=float)
        Qe = Q - N @ np.linalg.solve(R, N.T)
        Ae = A - B @ np.linalg.solve(R, N.T)
    else:
        Qe, Ae = Q, A
    eigs = np.linalg.eigvals(Ae)
    where = "(on or outside the unit circle)" if discrete else "(in the closed right half-plane)"
    # The margins are generous: this runs only after the solver failed, to name the likely cause.
    margin = np.sqrt(np.finfo(float).eps)
    found = weakest_mode(Ae, B, [lam for lam in eigs if needs_stabilising(lam, discrete, margin)], "right")
    if found is not None and found[1] <= margin:
        return f"{fn}: " + words["unstabilizable"].format(lam=found[0], where=where)
    edge = "(on the unit circle)" if discrete else "(on the imaginary axis)"
    found = weakest_mode(Ae, Qe, [lam for lam in eigs if on_boundary(lam, discrete, margin)], "left")
    if found is not None and found[1] <= margin:
        weight = words["weight"] if N is None else words["weight_with_N"]
        return f"{fn}: " + words["boundary"].format(lam=found[0], where=edge, weight=weight)
    worst = "spectral radius" if discrete else "largest real part"
    return (
        f"{fn}: no stabilising solution found (relative residual {float(diag.residual):.2g}, closed-loop "
        f"{worst} {float(diag.max_real_eig):.3g}); the pair is stabilizable and the weight sees the modes on "
        f"the stability boundary, so the problem is too ill-conditioned for {np.asarray(A).dtype} arithmetic "
        "here (rescale the model's units)"
    )


def _verify(fn, args, discrete, diag, words):
    """Eager calls raise on a failed solve; under jit/vmap the diagnostics carry it instead.

    Under ``grad`` the flag can be concrete while the numbers are tracers:
    the failure is still reported, without a diagnosis from traced inputs.
    """
    if is_traced(diag.ok) or bool(diag.ok):
        return
    if is_traced(*args, diag):
        raise ValueError(f"{fn}: no stabilising solution found (call {fn} outside the transformation for the reason)")
    raise ValueError(_explain_failure(fn, *args, discrete, diag, words))


def _from_system(fn, A, B, Q, R, N):
    """``(A, B, Q, R, N, sys_discrete)`` from either call form, ``fn(A, B, Q, R[, N])`` or ``fn(sys, Q, R[, N])``."""
    sys = as_statespace(A, fn)
    if sys is None:
        if Q is None or R is None:
            raise TypeError(f"{fn} needs Q and R: {fn}(A, B, Q, R[, N]) or {fn}(sys, Q, R[, N])")
        return A, B, Q, R, N, None
    if N is not None:
        raise TypeError(f"{fn}(sys, Q, R[, N]) takes at most four arguments")
    if Q is None:
        raise TypeError(f"{fn}(sys, Q, R[, N]) needs Q and R")
    return np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float), B, Q, R, is_discrete(sys)


def lqr(A, B, Q=None, R=None, N=None) -> LQRResult:
    """Continuous-time LQR: ``u = -K x`` minimising ``∫ xᵀQx + uᵀRu + 2xᵀNu dt``.

    Called as ``control.lqr``: ``lqr(A, B, Q, R[, N])`` or
    ``lqr(sys, Q, R[, N])`` with a ``control.StateSpace`` (a discrete-time
    ``sys`` gives :func:`dlqr`, as in python-control).

    Parameters
    ----------
    A : array, shape (n, n), or control.StateSpace
    B : array, shape (n, m)
    Q : array, shape (n, n), symmetric positive semidefinite
    R : array, shape (m, m), symmetric positive definite
    N : array, shape (n, m), optional
        Cross weight; ``[[Q, N], [Nᵀ, R]]`` must be positive semidefinite.

    Returns
    -------
    LQRResult
        ``K`` (m, n), ``P`` (n, n), ``E`` (n,) complex, as ``control.lqr``.
        In the inputs' dtype (float32 inputs give a float32 solve).
        Differentiable in A, B, Q, R and N (implicit function theorem) and
        vmappable over any of them.

    Raises
    ------
    ValueError
        For non-numeric or non-finite entries, wrong shapes, R not symmetric
        positive definite (singular R included), Q not symmetric positive
        semidefinite, and, after the solve, for a problem without a
        stabilising solution: ``(A, B)`` not stabilizable, or a mode on the
        imaginary axis that Q does not see (``(Q, A)`` not detectable there).
        Each names the argument. Under ``jit``/``vmap`` the value checks
        cannot run: use :func:`lqr_diagnostics`.
    TypeError
        For a missing Q or R.
    """
    A, B, Q, R, N, sys_discrete = _from_system("lqr", A, B, Q, R, N)
    if sys_discrete:
        return dlqr(A, B, Q, R, N)
    A, B, Q, R, N = _checked(A, B, Q, R, N)
    return _solve("lqr", A, B, Q, R, N, discrete=False, words=_LQR_WORDS)


def dlqr(A, B, Q=None, R=None, N=None) -> LQRResult:
    """Discrete-time LQR: ``u_k = -K x_k`` minimising ``Σ x_kᵀQx_k + u_kᵀRu_k + 2x_kᵀNu_k``.

    As :func:`lqr`, for ``x_{k+1} = A x_k + B u_k``, called as
    ``control.dlqr``: ``dlqr(A, B, Q, R[, N])`` or ``dlqr(sys, Q, R[, N])``
    with a discrete-time ``control.StateSpace``;
    ``K = (R + BᵀPB)⁻¹ (BᵀPA + Nᵀ)`` and ``E`` the eigenvalues of ``A - BK``.
    """
    A, B, Q, R, N, sys_discrete = _from_system("dlqr", A, B, Q, R, N)
    if sys_discrete is False:
        raise ValueError(
            "dlqr: sys must be a discrete-time system (sys.dt is 0, continuous time): use lqr, "
            "or discretise it (control.c2d / pendjax.c2d)"
        )
    A, B, Q, R, N = _checked(A, B, Q, R, N)
    return _solve("dlqr", A, B, Q, R, N, discrete=True, words=_LQR_WORDS)


def _solve_numpy(A, B, Q, R, N, discrete):
    """:func:`_lqr_core` / :func:`_dlqr_core` eagerly in numpy: the same solve and checks, nothing to compile.

    A first ``lqr`` in a fresh process took 5 s, nearly all of it XLA
    compiling the jitted solve for a 4×4 problem that numpy solves in a
    millisecond (python-control: 0.02 s); the result is the same to
    rounding. The arrays returned are JAX arrays, as from the jitted path.
    """
    P, K = gain_numpy(A, B, Q, R, N, discrete=discrete)
    with np.errstate(all="ignore"):
        E = NUMPY.eigvals(A - B @ K)
        diag = (_diagnose_dare if discrete else _diagnose_care)(A, B, Q, R, P, N, K, E, ops=NUMPY)
    return LQRResult(K, P, E), diag


def _solve(fn, A, B, Q, R, N, discrete, words, as_numpy=False):
    """The checked solve: eager numpy for concrete inputs, the jitted one for traced inputs (jit, vmap, grad).

    ``as_numpy``: return the eager path's numpy arrays as they are (for a caller that transforms them
    further); otherwise they come back as JAX arrays, by ``device_put`` (``jnp.asarray`` would compile a
    small program per shape on its first use).
    """
    if not is_traced(A, B, Q, R, N) and np.dtype(A.dtype) in _NUMPY_DTYPES:
        result, diag = _solve_numpy(*(None if M is None else np.asarray(M) for M in (A, B, Q, R, N)), discrete)
        if not as_numpy:
            result = LQRResult(*jax.device_put(tuple(result)))
    else:
        result, diag = (_dlqr_core if discrete else _lqr_core)(A, B, Q, R, N)
    _verify(fn, (A, B, Q, R, N), discrete, diag, words)
    return result


#: Dtypes the eager numpy solve takes (numpy's linear algebra has no float16 or bfloat16).
_NUMPY_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


def lqe(A, G, C=None, QN=None, RN=None) -> LQRResult:
    """Kalman–Bucy (LQE) gain by duality, as ``control.lqe``.

    Called as ``lqe(A, G, C, QN, RN)`` or ``lqe(sys, QN, RN)`` with a
    continuous-time ``control.StateSpace`` whose input matrix is the noise
    matrix G (python-control's convention: ``G = sys.B``, ``C = sys.C``).

    For ``ẋ = Ax + Bu + Gw``, ``y = Cx + v`` with noise intensities ``QN``
    (of w) and ``RN`` (of v): ``L = P Cᵀ RN⁻¹`` where P solves the filter
    Riccati equation, i.e. the LQR of ``(Aᵀ, Cᵀ, G QN Gᵀ, RN)``.

    Returns
    -------
    LQRResult
        ``L`` (n, p) in the ``K`` slot, ``P`` (n, n), and the eigenvalues of
        ``A - L C`` in ``E``.

    Raises
    ------
    ValueError
        As :func:`lqr`, in the filter's terms: ``(A, C)`` not detectable, or
        a mode on the imaginary axis the process noise does not excite.
    """
    sys = as_statespace(A, "lqe")
    if sys is not None:
        if QN is not None or RN is not None:
            raise TypeError("lqe(sys, QN, RN) takes three arguments (a cross covariance NN is not supported)")
        if is_discrete(sys):
            raise ValueError(
                "lqe: sys must be a continuous-time system (sys.dt is not 0): lqe is the "
                "Kalman–Bucy filter; for a discrete one use dlqr on the dual (Aᵀ, Cᵀ)"
            )
        A, G, C, QN, RN = sys.A, sys.B, sys.C, G, C
    elif C is None or QN is None or RN is None:
        raise TypeError("lqe needs A, G, C, QN and RN: lqe(A, G, C, QN, RN) or lqe(sys, QN, RN)")
    A = as_matrix("A", A)
    check_square("A", A)
    n = A.shape[0]
    G = as_matrix("G", G, (n, None))
    C = as_matrix("C", C if is_traced(C) or np.ndim(C) != 1 else np.asarray(C)[None, :], (None, n))
    QN = as_matrix("QN", QN, (G.shape[1], G.shape[1]))
    RN = as_matrix("RN", RN, (C.shape[0], C.shape[0]))
    check_symmetric_definite("QN", QN, positive=False)
    A, G, C, QN, RN = common_dtype(A, G, C, QN, RN)
    W = G @ QN @ G.T
    At, Ct, W, RN, _ = _checked(
        A.T, C.T, 0.5 * (W + W.T), RN, None, names=("A", "C", "G QN Gᵀ", "RN", "NN"), check_Q=False
    )
    dual = _solve("lqe", At, Ct, W, RN, None, discrete=False, words=_LQE_WORDS, as_numpy=True)
    result = LQRResult(dual.K.T, dual.P, dual.E)
    return result if is_traced(result) else LQRResult(*jax.device_put(tuple(result)))
