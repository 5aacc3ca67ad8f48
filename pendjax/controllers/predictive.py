"""003's unconstrained predictive controller in the Δu formulation, computed in JAX."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from .._pytree import param, pytree_dataclass, static_field
from ..actuators import Saturation
from ..linear import c2d
from ..plants.cartpole import THETA, THETA_DOT, CartPole
from .base import Controller
from .swing_up import force_for_acceleration

__all__ = ["PredictiveControl"]


@pytree_dataclass
class PredictiveControl(Controller):
    r"""Unconstrained MPC of the pendulum angle with a penalty on input moves (003, eqs. 30-35).

    Model (30): ``J_p θ̈ = m g l θ - m l a`` with the cart acceleration ``a``
    as input, discretised with zero-order hold at ``T0`` and augmented with
    the last input, ``x̂_k = (θ_k, θ̇_k, a_{k-1})``. With the prediction
    matrices ``P`` (N × 3) and ``H`` (N × N, lower-triangular Toeplitz of
    the impulse response) the optimum of
    ``J = Σ_{i=1}^{N} (r - θ_{k+i})² + λ Σ_{i=0}^{N-1} Δa_{k+i}²`` applied
    receding-horizon is ``Δa_k = e_1ᵀ (HᵀH + λI)⁻¹ Hᵀ (r - P x̂_k)`` (35), and
    ``a_k = a_{k-1} + Δa_k``. The acceleration is turned into the plant's
    input (force, or motor command) through the nominal model; the internal
    state is ``a_{k-1}``. Only the angle is regulated (as in the document):
    the cart drifts. Differentiable in λ and the model parameters; ``T0`` and
    ``N`` are static.

    The document's discretised model (T0 = 0.25 s: ``A_d = [[1.673, 0.3039],
    [5.917, 1.673]]``, ``B_d = (-0.069, -0.6)``) corresponds to
    ``J_p ≈ J + 2 m l²`` (``m g l / J_p = 19.45 s⁻²``); its own period
    measurement gives ``J + m l²`` (29.6 s⁻²), which the nominal model here uses.

    Parameters
    ----------
    model : CartPole
    lam : float
        Weight λ on the input moves (per (m/s²)²).
    period : float
        T0 in s (static).
    horizon : int
        N (static).
    saturation : Saturation, optional
        Limit on the plant input.
    """

    model: CartPole
    lam: float = param(default=0.1, constraint="positive")
    period: float = static_field(default=0.01)
    horizon: int = static_field(default=10)
    saturation: Saturation | None = None

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and self.period > 0):
            raise ValueError(f"PredictiveControl.period must be a positive number of seconds, got {self.period!r}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"PredictiveControl.horizon must be a positive integer, got {self.horizon!r}")

    def linear_model(self) -> tuple[jax.Array, jax.Array]:
        """Continuous ``(A, B)`` of (30), state (θ, θ̇), input cart acceleration."""
        J_p = self.model.pivot_inertia
        ml = self.model.m * self.model.l
        A = jnp.array([[0.0, 1.0], [ml * self.model.g / J_p, 0.0]])
        B = jnp.array([[0.0], [-ml / J_p]])
        return A, B

    def prediction_matrices(self) -> tuple[jax.Array, jax.Array]:
        """``(P, H)`` of (35) for the augmented model."""
        A, B = self.linear_model()
        Ad, Bd = c2d(A, B, float(self.period))  # float(): a static np.float64 period would promote to float64
        # Constants in the model's dtype (float32 in a float32 rollout): default-dtype ones would be float64 under x64.
        dtype = Ad.dtype
        At = jnp.block([[Ad, Bd], [jnp.zeros((1, 2), dtype), jnp.ones((1, 1), dtype)]])
        Bt = jnp.concatenate([Bd, jnp.ones((1, 1), dtype)], axis=0)
        Ct = jnp.array([[1.0, 0.0, 0.0]], dtype)
        rows, terms = [], []
        Ai = jnp.eye(3, dtype=dtype)
        for _ in range(self.horizon):
            terms.append((Ct @ Ai @ Bt)[0, 0])  # C Ã^i B̃, i = 0..N-1
            Ai = At @ Ai
            rows.append(Ct @ Ai)  # C Ã^{i+1}
        P = jnp.concatenate(rows, axis=0)
        markov = jnp.stack(terms)
        i, j = jnp.meshgrid(jnp.arange(self.horizon), jnp.arange(self.horizon), indexing="ij")
        H = jnp.where(i >= j, markov[jnp.clip(i - j, 0, self.horizon - 1)], 0.0)
        return P, H

    def gain(self) -> tuple[jax.Array, jax.Array]:
        """The first row of ``(HᵀH + λI)⁻¹ Hᵀ`` and ``P``: ``Δa = row @ (r - P x̂)``."""
        P, H = self.prediction_matrices()
        M = H.T @ H + self.lam * jnp.eye(self.horizon, dtype=H.dtype)
        return jnp.linalg.solve(M, H.T)[0], P

    def init(self, x0: jax.Array) -> Any:
        return jnp.zeros((), dtype=jnp.result_type(x0))

    def update(self, t: float | jax.Array, x: jax.Array, z: Any) -> tuple[jax.Array, Any]:
        row, P = self.gain()
        x_aug = jnp.stack([x[THETA], x[THETA_DOT], z])
        accel = z + row @ (-(P @ x_aug))
        u = force_for_acceleration(self.model, x, accel)
        u = u if self.saturation is None else self.saturation(u)
        return u, accel

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        raise NotImplementedError("PredictiveControl is a sampled controller (period T0); use update")
