"""Observer (Luenberger) gains by duality, and the 004 document's two designs."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ._checks import as_matrix, check_square
from .place import place

__all__ = ["observer_gain", "place_dyadic", "observer_gain_dyadic", "block_observer_gain"]


def observer_gain(A, C, poles) -> jax.Array:
    """Luenberger gain ``L`` (n, 1) placing the eigenvalues of ``A - L C`` for one output.

    By duality, ``L = place(Aᵀ, Cᵀ, poles)ᵀ``; same checks and gradients as
    :func:`~pendjax.design.place`.
    """
    A = jnp.asarray(A)
    C = jnp.atleast_2d(jnp.asarray(C))
    if C.shape[0] != 1:
        raise ValueError(
            f"observer_gain handles one output (C of shape (1, n)), got C of shape {C.shape}: use "
            "observer_gain_dyadic, block_observer_gain or lqe for several outputs"
        )
    return place(A.T, C.T, poles).T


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
    A = as_matrix("A", A)
    check_square("A", A)
    B = as_matrix("B", B, (A.shape[0], None))
    m = B.shape[1]
    d = jnp.ones(m) / jnp.sqrt(m) if direction is None else jnp.asarray(direction, dtype=A.dtype)
    if d.shape != (m,):
        raise ValueError(f"direction must have shape ({m},), got {d.shape}")
    k = place(A, B @ d[:, None], poles)
    return d[:, None] @ k


def observer_gain_dyadic(A, C, poles, direction=None) -> jax.Array:
    """Full-order observer gain for several outputs by :func:`place_dyadic` on the dual; ``L`` (n, p)."""
    return place_dyadic(jnp.asarray(A).T, jnp.atleast_2d(jnp.asarray(C)).T, poles, direction).T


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
