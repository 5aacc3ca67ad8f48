"""The plant protocol, and the base class of pendjax's own plants.

A plant is any pytree with

* ``dynamics(x, u, disturbance) -> ẋ`` for ``x`` (n,), ``u`` (m,);
* ``state_dim`` (or ``state_names``) and ``input_dim``;

and optionally ``angle_indices`` (the pendulum angles, θ = 0 upright, that
success criteria judge), ``rate_indices``, ``check()`` (validation at the
Python boundary), ``energy(x)``, ``elementwise``, ``sketch(x)`` (drawing),
``input_label`` (the input's name and unit, for figures) and
``linear_model() -> (A, B)`` (the linearisation at upright in closed form,
numpy; the simulator reads it to warn about unstable step sizes, and
linearises by ``jax.jacfwd`` without it).
Nothing needs to subclass :class:`Plant`; :func:`describe` reads the
protocol of any object and says clearly what is missing.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from .._pytree import check_fields

__all__ = ["Plant", "PlantInfo", "describe"]


class PlantInfo(NamedTuple):
    """What the simulator and the evaluations need to know of a plant (see :func:`describe`)."""

    state_dim: int
    input_dim: int
    angle_indices: tuple
    rate_indices: tuple
    elementwise: bool
    name: str


def describe(plant: Any, name: str = "plant") -> PlantInfo:
    """Read the plant protocol of any object; a clear ``ValueError`` naming ``name`` if it does not follow it.

    ``rate_indices`` default to ``angle + n/2`` (states are positions then
    velocities); a plant that orders its states otherwise sets them.
    """
    kind = type(plant).__name__
    if not callable(getattr(plant, "dynamics", None)):
        raise ValueError(f"{name} must be a plant: an object with dynamics(x, u, disturbance) -> x_dot "
                         f"(and state_dim, input_dim); got {kind}")
    n = getattr(plant, "state_dim", None)
    if n is None and getattr(plant, "state_names", None) is not None:
        n = len(plant.state_names)
    m = getattr(plant, "input_dim", None)
    for attr, v in (("state_dim", n), ("input_dim", m)):
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise ValueError(f"{name} ({kind}) must have a positive integer {attr}, got {v!r}")
    angles = tuple(int(i) for i in getattr(plant, "angle_indices", ()) or ())
    rates = getattr(plant, "rate_indices", None)
    rates = tuple(int(i) + n // 2 for i in angles) if rates is None else tuple(int(i) for i in rates)
    if len(rates) != len(angles) or any(not 0 <= i < n for i in angles + rates):
        raise ValueError(f"{name} ({kind}): angle_indices {angles} and rate_indices {rates} must be "
                         f"as many and within the {n} states")
    return PlantInfo(n, m, angles, rates, bool(getattr(type(plant), "elementwise", False)), kind)


def mechanical_linearization(D, K, C, e):
    """``(A, B)`` of ``D q̈ = K q + C q̇ + e u`` with ``x = (q, q̇)``: ``A = [[0, I], [D⁻¹K, D⁻¹C]]``, ``B = [0; D⁻¹e]``.

    The linearisation of a mechanical system at an equilibrium, from its mass
    matrix ``D``, stiffness ``K`` and damping ``C`` there and the input
    direction ``e`` (numpy, concrete values).
    """
    import numpy as np

    D, K, C, e = (np.asarray(a, dtype=float) for a in (D, K, C, e))
    q = D.shape[0]
    A = np.zeros((2 * q, 2 * q))
    A[:q, q:] = np.eye(q)
    A[q:, :q] = np.linalg.solve(D, K)
    A[q:, q:] = np.linalg.solve(D, C)
    B = np.zeros((2 * q, 1))
    B[q:, 0] = np.linalg.solve(D, e)
    return A, B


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
    #: State indices of the pendulum angles (θ = 0 upright): what "upright" means for success.
    angle_indices: ClassVar[tuple[int, ...]] = ()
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

    @property
    def angle_index(self) -> int:
        """The first pendulum angle's index (the only one for a single pendulum)."""
        return self.angle_indices[0]

    @property
    def rate_indices(self) -> tuple[int, ...]:
        """The rates of :attr:`angle_indices` (positions then velocities: ``i + n/2``)."""
        return tuple(i + self.state_dim // 2 for i in self.angle_indices)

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
        """The hanging (stable) equilibrium state, every pendulum angle at ``π``."""
        return jnp.zeros(self.state_dim).at[jnp.asarray(self.angle_indices)].set(jnp.pi)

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
