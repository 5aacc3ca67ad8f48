"""Python-boundary checks shared by the synthesis functions (skipped on traced values)."""

from __future__ import annotations

import numpy as np

from .._pytree import is_traced


def as_matrix(name, M, shape=None):
    """A 2-D float array (a 1-D one becomes a column); checks finiteness and shape when concrete."""
    import jax.numpy as jnp

    M = jnp.asarray(M)
    if M.ndim == 0:
        M = M.reshape(1, 1)
    if M.ndim == 1:
        M = M[:, None]
    if M.ndim != 2:
        raise ValueError(f"{name} must be a matrix, got shape {M.shape}")
    if shape is not None:
        want = tuple(M.shape[i] if s is None else s for i, s in enumerate(shape))
        if M.shape != want:
            raise ValueError(f"{name} must have shape {want}, got {M.shape}")
    if not is_traced(M) and not np.all(np.isfinite(np.asarray(M))):
        raise ValueError(f"{name} must be finite")
    return M


def check_square(name, M):
    if M.shape[0] != M.shape[1]:
        raise ValueError(f"{name} must be square, got shape {M.shape}")


def check_symmetric_definite(name, M, positive: bool):
    """Symmetric (to 1e-10 relative) and positive definite (or semidefinite)."""
    if is_traced(M):
        return
    M = np.asarray(M, dtype=float)
    check_square(name, M)
    scale = max(1.0, float(np.max(np.abs(M))))
    if np.max(np.abs(M - M.T)) > 1e-10 * scale:
        raise ValueError(f"{name} must be symmetric")
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    if positive and not np.all(eig > 0):
        raise ValueError(f"{name} must be positive definite (smallest eigenvalue {eig.min():.3g})")
    if not positive and not np.all(eig >= -1e-12 * scale):
        raise ValueError(f"{name} must be positive semidefinite (smallest eigenvalue {eig.min():.3g})")


def check_stabilizable(A, B, discrete: bool, what: str = "(A, B)"):
    """PBH test on the modes that need stabilising (Re λ ≥ 0, or |λ| ≥ 1 in discrete time)."""
    if is_traced(A, B):
        return
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        unstable = abs(lam) >= 1 - 1e-12 if discrete else lam.real >= -1e-12
        if unstable:
            M = np.hstack([A - lam * np.eye(n), B])
            s = np.linalg.svd(M, compute_uv=False)
            if s[-1] <= 1e-10 * max(1.0, s[0]):
                raise ValueError(
                    f"{what} is not stabilizable: the mode at {lam:.4g} can't be moved by the input"
                )
