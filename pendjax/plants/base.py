"""The plant interface shared by every pendulum model."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from .._pytree import check_fields

__all__ = ["Plant"]


def _scalar_input(u):
    """The single input: ``u`` of shape () or (1,) gives a scalar, (1, B) gives (B,) (component layout)."""
    u = jnp.asarray(u)
    return u if u.ndim == 0 else (u[0] if u.shape[0] == 1 else jnp.reshape(u, ()))


class Plant:
    """Base class of the differentiable plant models.

    A plant is a frozen pytree dataclass of physical parameters with a pure
    vector field. State vectors are ordered positions then velocities,
    ``(q, q̇)``, and ``θ = 0`` is upright for every pendulum.

    Subclasses define ``state_names``, ``input_dim``, :meth:`dynamics` and
    :meth:`energy`. Derived quantities (total mass, inertia about the pivot,
    ...) are methods or properties computed from the fields, never stored, so
    that perturbing one parameter changes everything that depends on it.
    """

    state_names: ClassVar[tuple[str, ...]] = ()
    input_dim: ClassVar[int] = 1
    #: Index of the pendulum angle in the state vector.
    angle_index: ClassVar[int] = 0
    #: True if :meth:`dynamics` also takes a state given as a tuple of ``n``
    #: component arrays of shape (B,) and an input of shape (m, B), by
    #: elementwise operations only, and returns shape (n, B). Batched
    #: rollouts then keep each state component as one contiguous array
    #: (struct of arrays), which XLA vectorises better than vmap's (B, n).
    elementwise: ClassVar[bool] = False

    @property
    def state_dim(self) -> int:
        """Number of states ``n``."""
        return len(self.state_names)

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: jax.Array = 0.0) -> jax.Array:
        """State derivative ``ẋ = f(x, u, d)``.

        Parameters
        ----------
        x : array, shape (n,)
            State.
        u : array, shape (m,) or ()
            Control input.
        disturbance : scalar
            Exogenous disturbance; its meaning is plant specific (see the
            subclass).

        Returns
        -------
        array, shape (n,)
        """
        raise NotImplementedError

    def energy(self, x: jax.Array) -> jax.Array:
        """Total mechanical energy, zero at rest upright."""
        raise NotImplementedError

    def upright(self) -> jax.Array:
        """The upright equilibrium state (all zeros)."""
        return jnp.zeros(self.state_dim)

    def hanging(self) -> jax.Array:
        """The hanging (stable) equilibrium state, ``θ = π``."""
        return jnp.zeros(self.state_dim).at[self.angle_index].set(jnp.pi)

    def equilibria(self) -> dict[str, jax.Array]:
        """The named equilibria at zero input: ``{"upright": ..., "hanging": ...}``."""
        return {"upright": self.upright(), "hanging": self.hanging()}

    def check(self):
        """Validate the parameters; return ``self`` so it chains.

        Raises
        ------
        ValueError
            Naming the offending field, for non-finite values, non-positive
            masses, lengths or inertias, and negative friction.
        """
        check_fields(self)
        return self

    def replace(self, **changes):
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)
