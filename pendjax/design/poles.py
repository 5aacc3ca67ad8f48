"""Unconstrained parametrisations of pole sets, for gradient descent on pole locations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass, static_field

__all__ = ["PoleParametrization"]

_KINDS = ("independent", "ordered", "free")


def _softplus_inverse(y):
    # log(e^y - 1), stable for large y.
    return y + jnp.log(-jnp.expm1(-y))


@pytree_dataclass
class PoleParametrization:
    r"""Map unconstrained ``θ`` (n,) to ``n_real`` real poles and ``n_pairs`` conjugate pairs.

    ``kind`` (static) chooses how:

    * ``"independent"`` (default): real pole ``i`` is
      ``p = -(margin + softplus(θ_i))``; pair ``j`` is ``σ ± jω`` with
      ``σ = -(margin + softplus(θ_a))``, ``ω = θ_b``. Every θ gives poles
      with real part ``< -margin``, and repeated poles are reachable. But
      the loss is a symmetric function of the poles, so at a repeated start
      every pole gets the same gradient and they move as one: the family
      then tunes a single number.
    * ``"ordered"``: the real poles by their gaps,
      ``p_1 = -(margin + softplus(θ_1))``, ``p_{k+1} = p_k - softplus(θ_{k+1})``
      (pairs as above). Still stable and conjugate-symmetric, but
      ``∂L/∂θ_k = softplus'(θ_k) Σ_{j≥k} ∂L/∂p_j`` differs between the
      poles even where the ``∂L/∂p_j`` are equal, so descent can spread
      poles that start (nearly) together. Repeated poles are limits (gap → 0).
    * ``"free"``: no stability constraint (``p_i = θ_i``, ``σ = θ_a``), for
      deliberately unstable designs such as 004's swing-up down controller.

    Attributes
    ----------
    n_real, n_pairs : int (static)
    margin : float (static)
        Minimum decay rate in 1/s (not used by ``"free"``).
    kind : str (static)
    """

    n_real: int = static_field()
    n_pairs: int = static_field(default=0)
    margin: float = static_field(default=0.0)
    kind: str = static_field(default="independent")

    def __post_init__(self):
        if self.kind not in _KINDS:
            raise ValueError(f"PoleParametrization.kind must be one of {_KINDS}, got {self.kind!r}")

    @property
    def size(self) -> int:
        """Number of unconstrained parameters (= number of poles)."""
        return self.n_real + 2 * self.n_pairs

    def _decay(self, t):
        return t if self.kind == "free" else -(self.margin + jax.nn.softplus(t))

    def to_poles(self, theta) -> jax.Array:
        """Poles (n,) complex: the real poles first, then each pair as ``σ+jω, σ-jω``."""
        theta = jnp.asarray(theta)
        if theta.shape != (self.size,):
            raise ValueError(f"theta must have shape ({self.size},), got {theta.shape}")
        t_real = theta[: self.n_real]
        if self.kind == "ordered" and self.n_real:
            real = self._decay(t_real[:1])
            if self.n_real > 1:
                real = jnp.concatenate([real, real[0] - jnp.cumsum(jax.nn.softplus(t_real[1:]))])
        else:
            real = self._decay(t_real)
        pair = theta[self.n_real :].reshape(self.n_pairs, 2)
        sigma = self._decay(pair[:, 0])
        omega = pair[:, 1]
        cplx = jnp.stack([sigma + 1j * omega, sigma - 1j * omega], axis=1).reshape(-1)
        return jnp.concatenate([real.astype(cplx.dtype), cplx])

    def from_poles(self, poles) -> jax.Array:
        """Inverse of :meth:`to_poles` for a pole set of this shape (order: reals, then pairs).

        ``"ordered"`` needs distinct real poles (a repeated one has an
        infinite θ); spread them slightly.
        """
        p = np.asarray(poles)
        real = np.sort(p[np.abs(p.imag) == 0].real)[::-1] if np.iscomplexobj(p) else np.sort(p)[::-1]
        cplx = p[np.abs(p.imag) > 0] if np.iscomplexobj(p) else np.zeros(0, complex)
        upper = cplx[cplx.imag > 0]
        if len(real) != self.n_real or len(upper) != self.n_pairs or len(cplx) != 2 * self.n_pairs:
            raise ValueError(f"poles: need {self.n_real} real poles and {self.n_pairs} conjugate pairs, got {p}")
        if self.kind != "free" and (np.any(real >= -self.margin) or np.any(upper.real >= -self.margin)):
            raise ValueError(f"poles must have real part < -{self.margin}, got {p}")
        if self.kind == "free":
            theta_real = jnp.asarray(real)
            pairs_re = jnp.asarray(upper.real)
        else:
            pairs_re = _softplus_inverse(jnp.asarray(-upper.real - self.margin))
            if self.kind == "ordered" and len(real) > 1:
                gaps = -np.diff(real)  # real is sorted from the slowest (largest) down
                if np.any(gaps <= 0):
                    raise ValueError(f"poles: the ordered parametrisation needs distinct real poles, got {real}")
                theta_real = jnp.concatenate(
                    [_softplus_inverse(jnp.asarray(-real[:1] - self.margin)), _softplus_inverse(jnp.asarray(gaps))]
                )
            else:
                theta_real = _softplus_inverse(jnp.asarray(-real - self.margin))
        theta_pairs = jnp.stack([pairs_re, jnp.asarray(upper.imag)], axis=1).reshape(-1)
        return jnp.concatenate([theta_real, theta_pairs])
