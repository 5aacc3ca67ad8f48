"""Unconstrained parametrisations of stable pole sets, for gradient descent on pole locations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass, static_field

__all__ = ["PoleParametrization"]


def _softplus_inverse(y):
    # log(e^y - 1), stable for large y.
    return y + jnp.log(-jnp.expm1(-y))


@pytree_dataclass
class PoleParametrization:
    r"""Map unconstrained ``θ`` (n,) to ``n_real`` real poles and ``n_pairs`` conjugate pairs, all stable.

    Real pole ``i``: ``p = -(margin + softplus(θ_i))``. Pair ``j``:
    ``σ ± jω`` with ``σ = -(margin + softplus(θ_a))``, ``ω = θ_b``. Every θ
    gives poles with real part ``< -margin``; conjugate symmetry holds by
    construction; repeated poles are reachable (and the Ackermann gain is
    smooth there). ``margin`` is a static minimum decay rate in 1/s.

    Attributes
    ----------
    n_real, n_pairs : int (static)
    margin : float (static)
    """

    n_real: int = static_field()
    n_pairs: int = static_field(0)
    margin: float = static_field(0.0)

    @property
    def size(self) -> int:
        """Number of unconstrained parameters (= number of poles)."""
        return self.n_real + 2 * self.n_pairs

    def to_poles(self, theta) -> jax.Array:
        """Poles (n,) complex: the real poles first, then each pair as ``σ+jω, σ-jω``."""
        theta = jnp.asarray(theta)
        if theta.shape != (self.size,):
            raise ValueError(f"theta must have shape ({self.size},), got {theta.shape}")
        real = -(self.margin + jax.nn.softplus(theta[: self.n_real]))
        pair = theta[self.n_real:].reshape(self.n_pairs, 2)
        sigma = -(self.margin + jax.nn.softplus(pair[:, 0]))
        omega = pair[:, 1]
        cplx = jnp.stack([sigma + 1j * omega, sigma - 1j * omega], axis=1).reshape(-1)
        return jnp.concatenate([real.astype(cplx.dtype), cplx])

    def from_poles(self, poles) -> jax.Array:
        """Inverse of :meth:`to_poles` for a stable pole set of this shape (order: reals, then pairs)."""
        p = np.asarray(poles)
        real = np.sort(p[np.abs(p.imag) == 0].real)[::-1] if np.iscomplexobj(p) else np.sort(p)[::-1]
        cplx = p[np.abs(p.imag) > 0] if np.iscomplexobj(p) else np.zeros(0, complex)
        upper = cplx[cplx.imag > 0]
        if len(real) != self.n_real or len(upper) != self.n_pairs or len(cplx) != 2 * self.n_pairs:
            raise ValueError(
                f"poles: need {self.n_real} real poles and {self.n_pairs} conjugate pairs, got {p}"
            )
        if np.any(real >= -self.margin) or np.any(upper.real >= -self.margin):
            raise ValueError(f"poles must have real part < -{self.margin}, got {p}")
        theta_real = _softplus_inverse(jnp.asarray(-real - self.margin))
        theta_pairs = jnp.stack([_softplus_inverse(jnp.asarray(-upper.real - self.margin)),
                                 jnp.asarray(upper.imag)], axis=1).reshape(-1)
        return jnp.concatenate([theta_real, theta_pairs])
