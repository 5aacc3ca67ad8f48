"""Observer (Luenberger) gains by duality, and the 004 document's two designs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import is_traced
from ._checks import as_matrix, check_square
from .place import _place

__all__ = ["observer_gain", "place_dyadic", "observer_gain_dyadic", "block_observer_gain"]

# The dual problem's words: observer gains are placements on (Aᵀ, Cᵀ), but a user
# who passed (A, C) must read about the observability of (A, C).
_DUAL_WORDS = dict(
    uncontrollable="(A, C) is not observable: the observability matrix has rank {rank} < {n}",
    ill="the observability matrix is ill-conditioned (cond = {cond:.3g})",
)
_DYADIC_WORDS = dict(
    uncontrollable="(A, B @ direction) is not controllable: the controllability matrix has rank {rank} < {n} "
    "(where (A, B) is controllable, another direction will do)",
    ill="the controllability matrix of (A, B @ direction) is ill-conditioned (cond = {cond:.3g})",
)
_DUAL_DYADIC_WORDS = dict(
    uncontrollable="(A, directionᵀ C) is not observable: the observability matrix has rank {rank} < {n} "
    "(where (A, C) is observable, another direction will do)",
    ill="the observability matrix of (A, directionᵀ C) is ill-conditioned (cond = {cond:.3g})",
)


def _as_output_matrix(C, n):
    """C as a (p, n) matrix; a 1-D C is one output row (python-control reads it so too)."""
    if np.ndim(C) == 1:
        # numpy for concrete values: an eager jnp operation compiles a small program on its first use.
        C = jnp.asarray(C)[None, :] if is_traced(C) else np.asarray(C)[None, :]
    C = as_matrix("C", C)
    if C.shape[1] != n:
        raise ValueError(f"C must have shape (p, {n}) (one row per output), got shape {C.shape}")
    return C


def observer_gain(A, C, poles) -> jax.Array:
    """Luenberger gain ``L`` (n, 1) placing the eigenvalues of ``A - L C`` for one output.

    By duality, ``L = place(Aᵀ, Cᵀ, poles)ᵀ``; same checks and gradients as
    :func:`~pendjax.design.place`, with the errors and warnings worded for
    ``(A, C)`` (observability, not controllability).
    """
    A = as_matrix("A", A)
    check_square("A", A)
    C = _as_output_matrix(C, A.shape[0])
    if C.shape[0] != 1:
        raise ValueError(
            f"observer_gain handles one output (C of shape (1, n)), got C of shape {C.shape}: use "
            "observer_gain_dyadic, block_observer_gain or lqe for several outputs"
        )
    return _place(A.T, C.T, poles, 1e12, None, fn="observer_gain", words=_DUAL_WORDS, names=("Aᵀ", "Cᵀ")).T


def place_dyadic(A, B, poles, direction=None) -> jax.Array:
    """Multi-input placement with a rank-one gain ``K = d kᵀ``.

    The inputs are combined along ``direction`` d (default: all inputs
    equally), and ``k`` places the poles of ``(A, B d)`` by Ackermann. Any
    poles can be placed when ``(A, B d)`` is controllable. The gain differs
    from the "robust" ``place`` of MATLAB/python-control (which spreads the
    effort over the inputs to make the eigenvectors well conditioned); it has
    exact gradients in the poles, including repeated ones.

    Returns
    -------
    K : array, shape (m, n)
    """
    return _place_dyadic(A, B, poles, direction, "place_dyadic", _DYADIC_WORDS, ("A", "B"))


def _place_dyadic(A, B, poles, direction, fn, words, names):
    nA, nB = names
    A = as_matrix(nA, A)
    check_square(nA, A)
    B = as_matrix(nB, B, (A.shape[0], None))
    m = B.shape[1]
    d = jnp.ones(m, dtype=A.dtype) / jnp.sqrt(m) if direction is None else jnp.asarray(direction, dtype=A.dtype)
    if d.shape != (m,):
        raise ValueError(f"direction must have shape ({m},), got {d.shape}")
    k = _place(A, B @ d[:, None], poles, 1e12, None, fn=fn, words=words, names=(nA, f"{nB} @ direction"))
    return d[:, None] @ k


def observer_gain_dyadic(A, C, poles, direction=None) -> jax.Array:
    """Full-order observer gain for several outputs by :func:`place_dyadic` on the dual; ``L`` (n, p)."""
    A = as_matrix("A", A)
    check_square("A", A)
    C = _as_output_matrix(C, A.shape[0])
    return _place_dyadic(A.T, C.T, poles, direction, "observer_gain_dyadic", _DUAL_DYADIC_WORDS, ("Aᵀ", "Cᵀ")).T


def block_observer_gain(A, C, blocks, poles_per_block) -> jax.Array:
    """Decoupled observer: one single-output observer per block of states.

    Parameters
    ----------
    A : array, shape (n, n)
        Must be block diagonal with respect to ``blocks`` (checked).
    C : array, shape (p, n)
        Output ``i`` must see only states of ``blocks[i]`` (checked).
    blocks : sequence of sequences of int
        State indices of each block, one block per output row of ``C``.
    poles_per_block : sequence of arrays
        Observer poles of each block.

    Returns
    -------
    L : array, shape (n, p)
        Block-structured gain; the eigenvalues of ``A - L C`` are the union
        of the blocks' poles.
    """
    A = jnp.asarray(A)
    C = jnp.atleast_2d(jnp.asarray(C))
    n, p = A.shape[0], C.shape[0]
    if len(blocks) != p or len(poles_per_block) != p:
        raise ValueError(f"blocks and poles_per_block need one entry per output ({p})")
    idx_all = sorted(i for b in blocks for i in b)
    if idx_all != list(range(n)):
        raise ValueError(f"blocks must partition the {n} states, got {blocks}")
    A_np, C_np = np.asarray(A), np.asarray(C)
    for i, b in enumerate(blocks):
        rest = [j for j in range(n) if j not in b]
        if np.any(A_np[np.ix_(b, rest)] != 0) or np.any(A_np[np.ix_(rest, b)] != 0):
            raise ValueError(f"A is not block diagonal for block {list(b)}")
        if np.any(C_np[i, rest] != 0):
            raise ValueError(f"output {i} sees states outside block {list(b)}")
    L = jnp.zeros((n, p), dtype=A.dtype)
    for i, (b, poles) in enumerate(zip(blocks, poles_per_block)):
        b = jnp.asarray(b)
        Lb = observer_gain(A[jnp.ix_(b, b)], C[i, b][None, :], poles)
        L = L.at[b, i].set(Lb[:, 0])
    return L
