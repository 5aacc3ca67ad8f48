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
protocol of any object and says clearly what is missing, and warns once
per class when a plant is not a pytree of its parameters.
:func:`plant_dataclass` makes a user's plain class one in a line.
"""

from __future__ import annotations

import dataclasses
import warnings
import weakref
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, NamedTuple, Self, TypeVar, cast, dataclass_transform, overload

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .._pytree import check_fields, is_dynamic, param, pytree_dataclass, static_field

__all__ = ["Plant", "PlantInfo", "describe", "plant_dataclass", "NotAPytreeWarning"]

#: Protocol attributes that are structure, never parameters: static in :func:`plant_dataclass` whatever the
#: annotation (an ``int`` state_dim traced by ``jit`` would no longer be an ``int``).
PROTOCOL_STATIC = (
    "state_dim",
    "input_dim",
    "angle_indices",
    "rate_indices",
    "state_names",
    "input_names",
    "output_names",
    "elementwise",
    "input_label",
)


class NotAPytreeWarning(UserWarning):
    """A plant is not a JAX pytree of its parameters: they cannot be sampled, differentiated or batched."""


_C = TypeVar("_C", bound=type)


@overload
def plant_dataclass(cls: _C, *, static: Sequence[str] = (), data: Sequence[str] = ()) -> _C: ...
@overload
def plant_dataclass(
    cls: None = None, *, static: Sequence[str] = (), data: Sequence[str] = ()
) -> Callable[[_C], _C]: ...
@dataclass_transform(frozen_default=True, field_specifiers=(dataclasses.field, static_field, param))
def plant_dataclass(cls: type | None = None, *, static: Sequence[str] = (), data: Sequence[str] = ()) -> Any:
    """Make a plain plant class a frozen dataclass registered as a JAX pytree, in one line.

    Its annotated fields become dataclass fields: numbers (``float``,
    ``int``, arrays, ``Any``, nested pytrees, unannotated) are pytree leaves,
    so ``jit``, ``vmap`` and ``grad`` see them and pendjax can sample,
    differentiate and batch them; strings, bools, functions, types and
    tuples of ints or strings (by annotation or by default) are static, as
    are the protocol attributes (``state_dim``, ``input_dim``,
    ``angle_indices``, ...) when they are fields. Class attributes without
    an annotation, and ``ClassVar`` ones, stay class attributes. A class
    that is already a dataclass keeps its options (frozen or not). A
    ``replace(**changes)`` method is added if the class has none.

    Parameters
    ----------
    cls : type
        The plant class (use as ``@plant_dataclass`` or ``@plant_dataclass(static=...)``).
    static : sequence of str
        More fields to keep static.
    data : sequence of str
        Fields to keep as leaves although their annotation or default looks
        static (a tuple of integer parameters, say).

    Returns
    -------
    type
        The class, now a frozen dataclass and a registered pytree.

    Raises
    ------
    ValueError
        When ``static`` or ``data`` names a field the class does not have.

    Examples
    --------
    >>> @plant_dataclass
    ... class Rod:
    ...     g: float = 9.81
    ...     l: float = 0.5
    ...     state_dim = 2
    ...     input_dim = 1
    ...     angle_indices = (0,)
    ...     def dynamics(self, x, u, disturbance=0.0):
    ...         return jnp.stack([x[1], self.g / self.l * jnp.sin(x[0]) + u[0] + disturbance])
    >>> jax.tree.leaves(Rod())
    [9.81, 0.5]
    """
    if cls is None:
        return lambda c: plant_dataclass(c, static=static, data=data)
    if not isinstance(cls, type):
        raise ValueError(f"plant_dataclass decorates a class, got {type(cls).__name__} {cls!r}")
    if "__dataclass_fields__" not in cls.__dict__:
        cls = dataclasses.dataclass(frozen=True)(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    protocol = tuple(n for n in PROTOCOL_STATIC if n in fields and n not in data and n not in static)
    cls = pytree_dataclass(cls, static=tuple(static) + protocol, data=data, infer_static=True)
    if not callable(getattr(cls, "replace", None)):

        def replace(self, **changes):
            """A copy with some fields changed (``dataclasses.replace``)."""
            return dataclasses.replace(self, **changes)

        replace.__qualname__ = f"{cls.__qualname__}.replace"
        cls.replace = replace  # type: ignore[attr-defined]  # added to the user's class here
    return cls


#: Plant classes :func:`describe` has looked at for being a pytree (it warns once per class, not per call).
_PYTREE_CHECKED: weakref.WeakSet[type] = weakref.WeakSet()


def _has_parameters(plant) -> bool:
    """Whether the plant holds values of its own (fields, instance attributes): a plant with none has nothing to
    sample or differentiate, and a pytree without leaves is then right."""
    if dataclasses.is_dataclass(plant):
        return bool(dataclasses.fields(plant))
    return bool(getattr(plant, "__dict__", None)) or bool(getattr(type(plant), "__slots__", ()))


def _warn_if_not_a_pytree(plant, name: str) -> None:
    cls = type(plant)
    if cls in _PYTREE_CHECKED:
        return
    _PYTREE_CHECKED.add(cls)
    leaves = jax.tree.leaves(plant)
    if len(leaves) == 1 and leaves[0] is plant:
        what = "is not a registered JAX pytree, so JAX sees it as one opaque constant"
    elif not any(is_dynamic(leaf) for leaf in leaves) and _has_parameters(plant):
        what = "is a JAX pytree without a numeric leaf: all its parameters are static"
    else:
        return
    warnings.warn(
        f"{name}: {cls.__module__}.{cls.__qualname__} {what}. Simulating this one plant works, "
        "but these do not: sampling its parameters (Problem(plants=...), RelativeSpread, robust.monte_carlo), "
        "gradients with respect to its parameters, and batches of plants in simulate_batch(plant_axis=...). "
        "Make its parameters leaves with the class decorator @pendjax.plant_dataclass (annotated numeric "
        "fields become leaves), or register it yourself (jax.tree_util.register_dataclass). "
        "(Warned once per class.)",
        NotAPytreeWarning,
        stacklevel=3,
    )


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

    Warns
    -----
    NotAPytreeWarning
        Once per class, when the plant is not a pytree with numeric leaves
        (see :func:`plant_dataclass`).
    """
    kind = type(plant).__name__
    if not callable(getattr(plant, "dynamics", None)):
        raise ValueError(
            f"{name} must be a plant: an object with dynamics(x, u, disturbance) -> x_dot "
            f"(and state_dim, input_dim); got {kind}"
        )
    n = getattr(plant, "state_dim", None)
    if n is None and getattr(plant, "state_names", None) is not None:
        n = len(plant.state_names)
    m = getattr(plant, "input_dim", None)
    for attr, v in (("state_dim", n), ("input_dim", m)):
        if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
            raise ValueError(f"{name} ({kind}) must have a positive integer {attr}, got {v!r}")
    n, m = cast(int, n), cast(int, m)  # checked just above
    angles = tuple(int(i) for i in getattr(plant, "angle_indices", ()) or ())
    rates = getattr(plant, "rate_indices", None)
    rates = tuple(int(i) + n // 2 for i in angles) if rates is None else tuple(int(i) for i in rates)
    if len(rates) != len(angles) or any(not 0 <= i < n for i in angles + rates):
        raise ValueError(
            f"{name} ({kind}): angle_indices {angles} and rate_indices {rates} must be "
            f"as many and within the {n} states"
        )
    _warn_if_not_a_pytree(plant, name)
    return PlantInfo(n, m, angles, rates, bool(getattr(type(plant), "elementwise", False)), kind)


def mechanical_linearization(
    D: npt.ArrayLike, K: npt.ArrayLike, C: npt.ArrayLike, e: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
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

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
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

    def check(self) -> Self:
        """Validate the parameters; return ``self`` so it chains.

        Raises
        ------
        ValueError
            Naming the offending field, for non-finite values, non-positive
            masses, lengths or inertias, and negative friction.
        """
        check_fields(self)
        return self

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]  # every concrete plant is a dataclass
