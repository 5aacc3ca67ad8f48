"""Output feedback through a Luenberger observer running in the loop."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import pytree_dataclass, static_field
from ..actuators import Saturation
from .base import Controller

__all__ = ["ObserverFeedback"]


@pytree_dataclass
class ObserverFeedback(Controller):
    r"""``u = sat(-K x̂)`` with ``dx̂/dt = A x̂ + B u + L (y - C x̂)`` and ``y = C x``.

    The observer is the linear model about the operating point (upright);
    its state is the controller's internal state, integrated with the plant
    at every RK4 stage. It sees the plant only through ``y = C x``
    (:meth:`measure`); the angles in ``y`` are wrapped to ``[-π, π)`` when
    ``wrap`` lists their output rows, so a wheel or pendulum that turned a
    full revolution is still near the operating point.

    Parameters
    ----------
    K : (m, n)
        State-feedback gain on the estimate.
    L : (n, p)
        Observer gain (``observer_gain``, ``block_observer_gain``, ``lqe``).
    A, B, C : arrays
        The controller's linear model: ``(n, n)``, ``(n, m)``, ``(p, n)``.
    x_hat0 : (n,), optional
        Initial estimate (default zeros: the controller knows nothing).
    saturation : Saturation, optional
    wrap : tuple of int
        Static: output rows that are angles to wrap.
    """

    K: jax.Array
    L: jax.Array
    A: jax.Array
    B: jax.Array
    C: jax.Array | np.ndarray
    x_hat0: ArrayLike | None = None
    saturation: Saturation | None = None
    wrap: tuple = static_field(default=())

    def measure(self, x: jax.Array) -> jax.Array:
        y = jnp.atleast_2d(self.C) @ x
        for i in self.wrap:
            y = y.at[i].set((y[i] + jnp.pi) % (2 * jnp.pi) - jnp.pi)
        return y

    def init(self, x0: jax.Array) -> Any:
        return jnp.zeros_like(x0) if self.x_hat0 is None else jnp.asarray(self.x_hat0, dtype=jnp.result_type(x0))

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        u = -jnp.atleast_2d(self.K) @ z
        return u if self.saturation is None else self.saturation(u)

    def derivative(self, t: float | jax.Array, x: jax.Array, z: Any, u: jax.Array) -> Any:
        y = self.measure(x)
        return self.A @ z + self.B @ u + self.L @ (y - jnp.atleast_2d(self.C) @ z)
