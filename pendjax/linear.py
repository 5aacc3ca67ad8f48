"""Linear analysis: exact linearisation, controllability, observability, ZOH discretisation."""

from __future__ import annotations

from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Linearization",
    "RankReport",
    "linearize",
    "ctrb",
    "obsv",
    "controllability",
    "observability",
    "c2d",
    "to_statespace",
    "from_statespace",
]


class Linearization(NamedTuple):
    """``δẋ = A δx + B δu`` about an operating point."""

    A: jax.Array
    B: jax.Array


class RankReport(NamedTuple):
    """A controllability or observability matrix with its numerical rank and 2-norm condition number."""

    matrix: jax.Array
    rank: jax.Array
    cond: jax.Array


def linearize(plant, x_eq=None, u_eq=None) -> Linearization:
    """Jacobians ``A = ∂f/∂x``, ``B = ∂f/∂u`` of ``plant.dynamics`` by ``jax.jacfwd``.

    Parameters
    ----------
    plant : plant
        Any object following the plant protocol (:func:`pendjax.plants.describe`).
    x_eq : array, shape (n,), optional
        Operating point (default: ``plant.upright()`` if it has one, else the origin).
    u_eq : array, shape (m,), optional
        Operating input (default: zero).

    Returns
    -------
    Linearization
        ``A`` (n, n), ``B`` (n, m). Exact to rounding (no finite differences),
        and differentiable with respect to the plant's parameters.
    """
    from .plants.base import describe

    info = describe(plant)
    n, m = info.state_dim, info.input_dim
    if x_eq is None:
        x_eq = plant.upright() if callable(getattr(plant, "upright", None)) else jnp.zeros(n)
    x_eq = jnp.asarray(x_eq, dtype=float)
    u_eq = jnp.zeros(m) if u_eq is None else jnp.reshape(jnp.asarray(u_eq, dtype=float), (m,))
    if x_eq.shape != (n,):
        raise ValueError(f"x_eq must have shape ({n},), got {x_eq.shape}")
    A = jax.jacfwd(lambda x: plant.dynamics(x, u_eq))(x_eq)
    B = jax.jacfwd(lambda u: plant.dynamics(x_eq, u))(u_eq)
    return Linearization(A, B)


def _check_pair(A, B, name_b="B"):
    A, B = jnp.asarray(A), jnp.asarray(B)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square (n, n), got shape {A.shape}")
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ValueError(f"{name_b} must have shape ({A.shape[0]}, m), got shape {B.shape}")
    return A, B


def ctrb(A, B) -> jax.Array:
    """Controllability matrix ``[B, AB, ..., A^{n-1} B]``, shape (n, n m)."""
    A, B = _check_pair(A, B)
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return jnp.concatenate(blocks, axis=1)


def obsv(A, C) -> jax.Array:
    """Observability matrix ``[C; CA; ...; C A^{n-1}]``, shape (n p, n)."""
    C = jnp.atleast_2d(jnp.asarray(C))
    return ctrb(jnp.asarray(A).T, C.T).T


def _rank_report(M, tol: Optional[float] = None) -> RankReport:
    s = jnp.linalg.svd(M, compute_uv=False)
    if tol is None:
        tol = s[0] * max(M.shape) * jnp.finfo(M.dtype).eps
    rank = jnp.sum(s > tol)
    return RankReport(M, rank, s[0] / s[-1])


def controllability(A, B, tol: Optional[float] = None) -> RankReport:
    """Controllability matrix, its rank (SVD, numpy's default tolerance) and condition number."""
    return _rank_report(ctrb(A, B), tol)


def observability(A, C, tol: Optional[float] = None) -> RankReport:
    """Observability matrix, its rank and condition number."""
    return _rank_report(obsv(A, C), tol)


def c2d(A, B, dt) -> Linearization:
    """Zero-order-hold discretisation by one matrix exponential.

    ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]``, so that
    ``x_{k+1} = A_d x_k + B_d u_k`` is exact for inputs held over each period.
    Differentiable in ``A``, ``B`` and ``dt``.
    """
    A, B = _check_pair(A, B)
    n, m = B.shape
    top = jnp.concatenate([A, B], axis=1)
    M = jnp.concatenate([top, jnp.zeros((m, n + m), dtype=top.dtype)], axis=0)
    E = jax.scipy.linalg.expm(M * dt)
    return Linearization(E[:n, :n], E[:n, n:])


def to_statespace(A, B, C=None, D=None, dt=None):
    """A ``control.StateSpace`` from JAX/numpy matrices (``C = I``, ``D = 0`` by default)."""
    import control

    A, B = (np.asarray(M, dtype=float) for M in _check_pair(A, B))
    n, m = B.shape
    C = np.eye(n) if C is None else np.atleast_2d(np.asarray(C, dtype=float))
    D = np.zeros((C.shape[0], m)) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
    if dt is None:
        return control.ss(A, B, C, D)
    return control.ss(A, B, C, D, dt)


def from_statespace(sys):
    """``(A, B, C, D)`` as JAX arrays from a ``control.StateSpace``."""
    return tuple(jnp.asarray(np.asarray(M, dtype=float)) for M in (sys.A, sys.B, sys.C, sys.D))
