"""A linear time-invariant plant ``ẋ = A x + B u``: a python-control ``StateSpace`` as a pendjax plant."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NoReturn, Self

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike

from .._pytree import is_traced, pytree_dataclass, static_field
from ..fastmath import matvec
from .base import Plant

if TYPE_CHECKING:
    import control

__all__ = ["LinearPlant"]

_MATRICES = ("A", "B", "C", "D", "E")


@pytree_dataclass
class LinearPlant(Plant):
    r"""Continuous-time linear plant ``ẋ = A x + B u + E d``, ``y = C x + D u``.

    A plant like any other: :func:`pendjax.simulate`, :func:`pendjax.simulate_batch`,
    :func:`pendjax.linearize` (which returns ``A`` and ``B`` exactly) and
    ``jax.grad`` (with respect to any of its matrices) take it. The matrices
    are pytree leaves; the names and index tuples are static. Build one from
    python-control with :meth:`from_statespace`, or from matrices directly.

    Parameters
    ----------
    A : array, shape (n, n)
        State matrix.
    B : array, shape (n, m)
        Input matrix; a vector of shape (n,) is a single-input column.
    C : array, shape (p, n), optional
        Output matrix (default: ``None``, the identity: the outputs are the states).
    D : array, shape (p, m), optional
        Feedthrough (default: ``None``, zero).
    E : array, shape (n, q), optional
        How the disturbance ``d`` of a rollout enters (default: ``None``, an
        input disturbance ``ẋ = A x + B (u + d)``, the load disturbance that
        python-control's ``feedback(sys, K)`` takes as its input).
    state_names, input_names, output_names : tuple of str, optional
        Labels (static), carried to and from python-control.
    angle_indices : tuple of int
        States that are pendulum angles (θ = 0 upright), for success criteria
        and basins (default: none; a linearised pendulum sets them).
    rate_indices : tuple of int, optional
        The rates of ``angle_indices`` (default: ``i + n // 2``, positions then velocities).

    Notes
    -----
    The state is the deviation from the operating point the model was
    linearised about, so :meth:`upright` is the origin. ``C`` and ``D`` do
    not enter the dynamics: the controller sees the full state, as for every
    pendjax plant; they give :meth:`outputs` and go back to python-control
    with :func:`pendjax.to_statespace`. Only continuous time: pendjax integrates
    vector fields, so :meth:`from_statespace` refuses a discrete-time system
    (a sampled loop is a :class:`pendjax.Sampled` controller on this plant).
    """

    A: Any
    B: Any
    C: Any | None = None
    D: Any | None = None
    E: Any | None = None
    # Per instance here, per class on the built-in plants (the protocol reads either).
    state_names: tuple | None = static_field(default=None)  # type: ignore[misc,assignment]
    input_names: tuple | None = static_field(default=None)
    output_names: tuple | None = static_field(default=None)
    angle_indices: tuple = static_field(default=())  # type: ignore[misc]
    rate_indices: tuple | None = static_field(default=None)  # type: ignore[misc,assignment]

    def __post_init__(self):
        # JAX rebuilds the object from arbitrary leaves (tracers, vmap axis specs, None), so only a
        # user's nested lists are converted here: left as they are they would be many scalar leaves.
        for name in _MATRICES:
            value = getattr(self, name)
            if isinstance(value, (list, tuple)) or (isinstance(value, np.ndarray) and value.dtype.kind in "biu"):
                value = np.asarray(value, dtype=float)
                object.__setattr__(self, name, value)
            if (
                name == "B"
                and isinstance(value, (np.ndarray, jax.Array))
                and not is_traced(value)
                and np.ndim(value) == 1
            ):
                object.__setattr__(self, name, value[:, None])
        for name in ("state_names", "input_names", "output_names"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                object.__setattr__(self, name, tuple(value))
        object.__setattr__(self, "angle_indices", tuple(int(i) for i in self.angle_indices))
        rates = self.rate_indices
        if rates is None and self.angle_indices:
            n = np.shape(self.A)[-1] if np.ndim(self.A) >= 2 else 0
            rates = tuple(i + n // 2 for i in self.angle_indices)
        object.__setattr__(self, "rate_indices", None if rates is None else tuple(int(i) for i in rates))

    @classmethod
    def from_statespace(
        cls,
        sys: control.StateSpace,
        *,
        angle_indices: Sequence[int] = (),
        rate_indices: Sequence[int] | None = None,
        disturbance_matrix: npt.ArrayLike | None = None,
    ) -> LinearPlant:
        """The plant of a continuous-time ``control.StateSpace``, its labels as names.

        Parameters
        ----------
        sys : control.StateSpace
            Continuous time (``dt`` 0 or unspecified).
        angle_indices, rate_indices : tuple of int, optional
            As for the constructor.
        disturbance_matrix : array, shape (n, q), optional
            ``E`` (default: the input disturbance).

        Raises
        ------
        TypeError
            When ``sys`` is not a ``control.StateSpace`` (a transfer function
            has no unique state: realise it with ``control.ss(sys)`` first).
        ValueError
            When ``sys`` is discrete time.
        """
        import control

        if not isinstance(sys, control.StateSpace):
            hint = " (realise a transfer function with control.ss(sys))" if isinstance(sys, control.LTI) else ""
            raise TypeError(f"sys must be a control.StateSpace{hint}, got {type(sys).__name__}")
        if sys.isdtime(strict=True):
            raise ValueError(
                f"sys is discrete time (dt = {sys.dt}); LinearPlant is continuous time, as pendjax "
                "integrates ẋ = A x + B u. Give the continuous model (a sampled loop is a "
                "pendjax.Sampled controller on it)"
            )
        A, B, C, D = (np.array(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
        E = None if disturbance_matrix is None else np.asarray(disturbance_matrix, dtype=float)
        return cls(
            A,
            B,
            C,
            D,
            E,
            state_names=tuple(sys.state_labels),
            input_names=tuple(sys.input_labels),
            output_names=tuple(sys.output_labels),
            angle_indices=tuple(angle_indices),
            rate_indices=None if rate_indices is None else tuple(rate_indices),
        ).check()

    @property
    def state_dim(self) -> int:
        """Number of states ``n`` (``A.shape[-1]``, so a stacked batch of plants has it too)."""
        return int(np.shape(self.A)[-1])

    @property
    def input_dim(self) -> int:  # type: ignore[override]  # the plants' class attribute, derived from B here
        """Number of inputs ``m``."""
        return int(np.shape(self.B)[-1])

    @property
    def output_dim(self) -> int:
        """Number of outputs ``p`` (``n`` when ``C`` is the default identity)."""
        return self.state_dim if self.C is None else int(np.shape(self.C)[-2])

    @property
    def input_label(self) -> str:
        """The first input's name, for figures."""
        return self.input_names[0] if self.input_names else "u"

    def dynamics(self, x: jax.Array, u: jax.Array, disturbance: float | jax.Array = 0.0) -> jax.Array:
        """``ẋ = A x + B u + E d`` for ``x`` (n,), ``u`` (m,) (or () for one input) and ``d``.

        With the default ``E`` the disturbance adds to the input, ``B (u + d)``:
        a scalar ``d`` adds to every input, or give one of shape (m,).
        """
        m = self.input_dim
        u = jnp.reshape(jnp.asarray(u), (m,))
        d = jnp.asarray(disturbance)
        if self.E is None:
            return matvec(self.A, x) + matvec(self.B, u + jnp.broadcast_to(d, (m,)))
        q = int(np.shape(self.E)[-1])
        return matvec(self.A, x) + matvec(self.B, u) + matvec(self.E, jnp.broadcast_to(d, (q,)))

    def linear_model(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A, B)`` as numpy arrays (concrete values only): the plant is its own linearisation, at every point."""
        return np.asarray(self.A, dtype=float), np.asarray(self.B, dtype=float)

    def outputs(self, x: ArrayLike, u: ArrayLike | None = None) -> jax.Array:
        """``y = C x + D u`` for states ``x`` (..., n) and inputs ``u`` (..., m) with the same leading axes.

        ``u`` may be left out when ``D`` is zero. For a :class:`~pendjax.Trajectory`,
        whose ``us`` has one sample fewer than ``xs``, pass ``traj.xs[..., :-1, :]``.
        """
        x = jnp.asarray(x)
        y = x if self.C is None else jnp.einsum("pn,...n->...p", jnp.asarray(self.C), x)
        if self.D is not None:
            if u is None:
                if not is_traced(self.D) and not np.any(np.asarray(self.D)):
                    return y
                raise ValueError("u must be given: this plant's D is not zero")
            y = y + jnp.einsum("pm,...m->...p", jnp.asarray(self.D), jnp.asarray(u))
        return y

    def upright(self) -> jax.Array:
        """The operating point the model describes: the origin."""
        return jnp.zeros(self.state_dim)

    def hanging(self) -> NoReturn:
        """Not defined: a linear model knows only the operating point it was linearised about."""
        raise ValueError(
            "LinearPlant has no hanging equilibrium: it is a model about one operating point "
            "(the origin); linearise the nonlinear plant about its hanging state for that"
        )

    def equilibria(self) -> dict:
        """``{"origin": 0}``: the operating point (every state with ``A x = 0`` is one too)."""
        return {"origin": self.upright()}

    def energy(self, x: jax.Array) -> NoReturn:
        """Not defined for a general linear model."""
        raise NotImplementedError("LinearPlant has no energy: a general linear model has no mechanical meaning")

    def check(self) -> Self:
        """Validate shapes, values and indices at the Python boundary; return ``self``.

        Raises
        ------
        ValueError
            Naming the matrix and the shape it must have, for a non-finite
            or complex matrix, and for names or indices that do not fit.
        TypeError
            For a matrix that is not numeric.
        """
        name = type(self).__name__
        # Trailing axes only: a stacked batch of plants (simulate_batch's plant_axis) is checked as a whole.
        shape = np.shape(self.A)
        if len(shape) < 2 or shape[-1] != shape[-2] or shape[-1] < 1:
            raise ValueError(f"{name}.A must be a square matrix (n, n) with n >= 1, got shape {shape}")
        n = shape[-1]
        shape = np.shape(self.B)
        if len(shape) < 2 or shape[-2] != n or shape[-1] < 1:
            raise ValueError(f"{name}.B must have shape ({n}, m) with m >= 1, got shape {shape}")
        m = shape[-1]
        p = n if self.C is None else (np.shape(self.C)[-2] if np.ndim(self.C) >= 2 else None)
        for field, rows, cols in (("C", p, n), ("D", p, m), ("E", n, None)):
            M = getattr(self, field)
            if M is None:
                continue
            shape = np.shape(M)
            if len(shape) < 2 or rows is None or shape[-2] != rows or (cols is not None and shape[-1] != cols):
                expected = f"({'p' if rows is None else rows}, {'q' if cols is None else cols})"
                raise ValueError(f"{name}.{field} must have shape {expected}, got shape {shape}")
        for field in _MATRICES:
            M = getattr(self, field)
            if M is None or is_traced(M):
                continue
            kind = np.asarray(M).dtype.kind
            if kind == "c":
                raise ValueError(f"{name}.{field} must be real, got a complex matrix")
            if kind not in "biuf":
                raise TypeError(f"{name}.{field} must be a numeric matrix, got dtype {np.asarray(M).dtype}")
            if not np.all(np.isfinite(np.asarray(M, dtype=float))):
                raise ValueError(f"{name}.{field} must be finite")
        for field, size in (("state_names", n), ("input_names", m), ("output_names", p)):
            names = getattr(self, field)
            if names is not None and (len(names) != size or not all(isinstance(s, str) for s in names)):
                raise ValueError(f"{name}.{field} must be {size} strings, got {names!r}")
        angles, rates = self.angle_indices, self.rate_indices or ()
        if len(angles) != len(rates) or any(not 0 <= i < n for i in angles + rates):
            raise ValueError(
                f"{name}: angle_indices {angles} and rate_indices {rates} must be as many and within the {n} states"
            )
        return self
