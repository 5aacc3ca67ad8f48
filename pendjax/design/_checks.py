"""Python-boundary checks shared by the synthesis functions (value checks are skipped on traced values)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .._pytree import is_traced

if TYPE_CHECKING:
    import control
    import jax


def _eps(dtype) -> float:
    return float(np.finfo(dtype).eps) if np.issubdtype(dtype, np.inexact) else float(np.finfo(float).eps)


def as_matrix(name: str, M: Any, shape: Sequence[int | None] | None = None) -> np.ndarray | jax.Array:
    """A 2-D real float array (a 0-D one becomes 1×1, a 1-D one a column); checks dtype, shape and finiteness.

    Integer and boolean input becomes the default float type; float32 stays
    float32 (the caller decides the common dtype). A concrete input comes
    back as a numpy array, in the dtype JAX would give it (float64 becomes
    float32 without x64): the checks and the eager solves then run in numpy
    with nothing to compile (``jnp.asarray`` compiles a small program per
    shape on its first use). A traced one comes back as a JAX array.
    """
    import jax
    import jax.numpy as jnp

    if isinstance(M, (str, bytes)) or M is None:
        raise ValueError(f"{name} must be a real matrix (array-like of numbers), got {type(M).__name__} {M!r}")
    if is_traced(M):
        M = jnp.asarray(M)
        if not jnp.issubdtype(M.dtype, jnp.inexact):
            M = M.astype(jnp.result_type(float))
        elif jnp.issubdtype(M.dtype, jnp.complexfloating):
            raise ValueError(f"{name} must be a real matrix, got dtype {M.dtype}")
    else:
        try:
            M = np.asarray(M)
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"{name} must be a real matrix (array-like of numbers), got {type(M).__name__}: {err}"
            ) from None
        if M.dtype.kind not in "biuf":
            what = "complex" if M.dtype.kind == "c" else f"dtype {M.dtype}"
            raise ValueError(f"{name} must be a real matrix (array-like of numbers), got {what}")
        dtype = M.dtype if M.dtype.kind == "f" else jnp.result_type(float)
        M = M.astype(jax.dtypes.canonicalize_dtype(dtype), copy=False)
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
    if not is_traced(M) and not np.all(np.isfinite(M)):
        raise ValueError(f"{name} must be finite (it has NaN or inf entries)")
    return M


def common_dtype(*arrays: np.ndarray | jax.Array) -> tuple[np.ndarray | jax.Array, ...]:
    """Cast to one float dtype: float32 only when every input is float32 (or lower), as JAX promotes.

    numpy arrays stay numpy arrays when none of the inputs is traced (see :func:`as_matrix`).
    """
    import jax.numpy as jnp

    dt = jnp.result_type(*arrays)
    if not is_traced(*arrays):
        return tuple(np.asarray(a, dt) for a in arrays)
    return tuple(jnp.asarray(a, dt) for a in arrays)


def check_square(name: str, M: np.ndarray | jax.Array) -> None:
    if M.shape[0] != M.shape[1]:
        raise ValueError(f"{name} must be square, got shape {M.shape}")


def check_symmetric_definite(name: str, M: np.ndarray | jax.Array, positive: bool) -> None:
    """Symmetric and positive definite (or semidefinite), to tolerances scaled to M's dtype.

    "Positive definite" is read numerically: an R whose smallest eigenvalue
    is at rounding level relative to its largest is singular (``R⁻¹`` would
    be rounding noise), and is reported as such.
    """
    if is_traced(M):
        return
    eps = _eps(np.asarray(M).dtype)
    M = np.asarray(M, dtype=float)
    check_square(name, M)
    n = M.shape[0]
    scale = float(np.max(np.abs(M))) if M.size else 0.0
    if np.max(np.abs(M - M.T), initial=0.0) > max(1e-10, 100 * eps) * max(1.0, scale):
        raise ValueError(f"{name} must be symmetric (largest asymmetry {np.max(np.abs(M - M.T)):.3g})")
    eig = np.linalg.eigvalsh(0.5 * (M + M.T))
    if positive:
        if not np.all(eig > 0):
            raise ValueError(f"{name} must be positive definite (smallest eigenvalue {eig.min():.3g})")
        if eig.min() <= 10 * n * eps * eig.max():
            raise ValueError(
                f"{name} must be positive definite, but it is singular to rounding (smallest eigenvalue "
                f"{eig.min():.3g}, largest {eig.max():.3g}): a singular {name} makes a singular (cheap-control) "
                f"problem, which the Riccati equation cannot express"
            )
    elif not np.all(eig >= -max(1e-12, 10 * n * eps) * max(1.0, scale)):
        raise ValueError(f"{name} must be positive semidefinite (smallest eigenvalue {eig.min():.3g})")


def check_joint_weight(
    Q: np.ndarray | jax.Array,
    R: np.ndarray | jax.Array,
    N: np.ndarray | jax.Array | None,
    names: tuple[str, str, str] = ("Q", "R", "N"),
) -> None:
    """The cost ``xᵀQx + uᵀRu + 2xᵀNu`` is bounded below only if ``[[Q, N], [Nᵀ, R]] ⪰ 0``."""
    if N is None or is_traced(Q, R, N):
        return
    nQ, nR, nN = names
    Q, R, N = (np.asarray(M, dtype=float) for M in (Q, R, N))
    W = np.block([[0.5 * (Q + Q.T), N], [N.T, 0.5 * (R + R.T)]])
    eig = np.linalg.eigvalsh(W)
    eps = max(_eps(np.asarray(Q).dtype), np.finfo(float).eps)
    if eig.min() < -max(1e-12, 10 * W.shape[0] * eps) * max(1.0, float(np.max(np.abs(W)))):
        raise ValueError(
            f"{nN}: the joint weight [[{nQ}, {nN}], [{nN}ᵀ, {nR}]] must be positive semidefinite "
            f"(smallest eigenvalue {eig.min():.3g}); otherwise the cost is unbounded below"
        )


def _pbh_ratio(M, lam, W, side):
    """Smallest singular value of ``[M - λI, W]`` (side "right") or ``[M - λI; W]`` relative to the largest."""
    n = M.shape[0]
    shifted = M - lam * np.eye(n)
    stacked = np.hstack([shifted, W]) if side == "right" else np.vstack([shifted, W])
    s = np.linalg.svd(stacked, compute_uv=False)
    return s[-1] / max(1.0, s[0])


def needs_stabilising(lam: complex, discrete: bool, tol: float = 1e-12) -> bool:
    return abs(lam) >= 1 - tol if discrete else lam.real >= -tol


def on_boundary(lam: complex, discrete: bool, tol: float) -> bool:
    return abs(abs(lam) - 1) <= tol if discrete else abs(lam.real) <= tol * max(1.0, abs(lam))


def weakest_mode(A: np.ndarray, W: np.ndarray, modes: Iterable[complex], side: str) -> tuple[complex, float] | None:
    """The mode among ``modes`` that ``W`` reaches least (PBH test), with its relative margin."""
    best = None
    for lam in modes:
        r = _pbh_ratio(A, lam, W, side)
        if best is None or r < best[1]:
            best = (lam, r)
    return best


def as_statespace(obj: Any, fn: str) -> control.StateSpace | None:
    """The python-control ``StateSpace`` ``obj`` is, or None for anything else (matrices).

    Only objects from the ``control`` package are looked at, so python-control
    is imported only when one is passed. Another LTI object (a transfer
    function) is refused, as python-control refuses it.
    """
    module = type(obj).__module__ or ""
    if not module.startswith("control"):
        return None
    import control

    if isinstance(obj, control.StateSpace):
        return obj
    if isinstance(obj, control.LTI):
        raise ValueError(
            f"{fn}: sys must be a state-space system (control.StateSpace), got {type(obj).__name__}; "
            "convert it with control.ss"
        )
    return None


def is_discrete(sys: control.StateSpace) -> bool:
    """python-control's strict test: ``dt`` is a positive period or True (unspecified period)."""
    dt = sys.dt
    return dt is not None and dt is not False and dt != 0
