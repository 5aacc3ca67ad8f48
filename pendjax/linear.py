"""Linear analysis: exact linearisation, controllability, observability, ZOH discretisation, python-control interop."""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.typing import ArrayLike

from ._pytree import filter_jit, is_dynamic, is_traced

if TYPE_CHECKING:
    import control

__all__ = [
    "Linearization",
    "RankReport",
    "linearize",
    "ctrb",
    "obsv",
    "controllability",
    "observability",
    "c2d",
    "to_statespace",
    "from_statespace",
    "StateSpaceMatrices",
    "closed_loop",
]


class Linearization(NamedTuple):
    """``δẋ = A δx + B δu`` about an operating point."""

    A: jax.Array
    B: jax.Array


class RankReport(NamedTuple):
    """A controllability or observability matrix with its numerical rank and 2-norm condition number."""

    matrix: jax.Array
    rank: jax.Array
    cond: jax.Array


def linearize(plant: Any, x_eq: npt.ArrayLike | None = None, u_eq: npt.ArrayLike | None = None) -> Linearization:
    """Jacobians ``A = ∂f/∂x``, ``B = ∂f/∂u`` of ``plant.dynamics`` by ``jax.jacfwd``.

    Parameters
    ----------
    plant : plant
        Any object following the plant protocol (:func:`pendjax.plants.describe`).
    x_eq : array, shape (n,), optional
        Operating point (default: ``plant.upright()`` if it has one, else the origin).
    u_eq : array, shape (m,), optional
        Operating input (default: zero).

    Returns
    -------
    Linearization
        ``A`` (n, n), ``B`` (n, m). Exact to rounding (no finite differences),
        and differentiable with respect to the plant's parameters.

    Notes
    -----
    A plant that is a pytree of numbers and arrays (pendjax's own, and any
    :func:`~pendjax.plants.plant_dataclass`) is linearised by one jitted
    program per plant structure, its parameters traced: the first call
    compiles that one small program (a tenth of a second for the cart-pole),
    where running ``jacfwd`` eagerly compiled each of its ~80 operations
    (4.7 s in a fresh process). Inside a caller's ``jit``/``vmap``/``grad``
    the program is inlined as any jitted function is. A plant with static
    leaves (a function, an opaque object) is linearised eagerly, as before:
    a compiled program keyed on such a leaf could outlive a change to it;
    so are dynamics that read values in Python, which ``jit`` cannot trace.
    """
    from .plants.base import describe

    info = describe(plant)
    n, m = info.state_dim, info.input_dim
    x_eq, u_eq = _as_point(x_eq), _as_point(u_eq)
    if x_eq is not None and np.shape(x_eq) != (n,):
        raise ValueError(f"x_eq must have shape ({n},), got {np.shape(x_eq)}")
    if all(is_dynamic(leaf) for leaf in jax.tree.leaves(plant)):
        try:
            return _linearize_jit(plant, x_eq, u_eq, n=n, m=m)
        except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            # Dynamics that read values in Python (if x[1] > 0, np.asarray(...)) cannot be traced by jit; eager
            # jacfwd works on them (its primal values are concrete), as it always did.
            if is_traced(plant, x_eq, u_eq):
                raise
    return _linearize(plant, x_eq, u_eq, n=n, m=m)


def _as_point(v):
    """An operating point given as a list or tuple of numbers becomes one numpy array (one jit argument, not
    one per entry); arrays and anything else pass as they are."""
    if isinstance(v, (list, tuple)):
        try:
            arr = np.asarray(v)
        except (TypeError, ValueError):
            return v
        return arr if arr.dtype.kind in "biuf" else v
    return v


def _linearize(plant, x_eq, u_eq, *, n, m):
    """The Jacobians at ``(x_eq, u_eq)`` (None: the defaults); traceable, jitted by :data:`_linearize_jit`."""
    if x_eq is None:
        x_eq = plant.upright() if callable(getattr(plant, "upright", None)) else jnp.zeros(n)
    x_eq = jnp.asarray(x_eq, dtype=float)
    u_eq = jnp.zeros(m) if u_eq is None else jnp.reshape(jnp.asarray(u_eq, dtype=float), (m,))
    if x_eq.shape != (n,):
        raise ValueError(f"x_eq must have shape ({n},), got {x_eq.shape}")
    # One forward-mode pass for both (n + m tangents): half the program of a jacfwd for each.
    A, B = jax.jacfwd(lambda x, u: plant.dynamics(x, u), argnums=(0, 1))(x_eq, u_eq)
    return Linearization(A, B)


#: One program per plant structure (filter semantics: the node types are part of the key, which plain
#: jit's PyTreeDef equality ignores for registered dataclasses).
_linearize_jit = filter_jit(_linearize, static_argnames=("n", "m"))


def _check_pair(A: ArrayLike, B: ArrayLike, name_b: str = "B") -> tuple[jax.Array, jax.Array]:
    A, B = jnp.asarray(A), jnp.asarray(B)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square (n, n), got shape {A.shape}")
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != A.shape[0]:
        raise ValueError(f"{name_b} must have shape ({A.shape[0]}, m), got shape {B.shape}")
    return A, B


def ctrb(A: ArrayLike, B: ArrayLike) -> jax.Array:
    """Controllability matrix ``[B, AB, ..., A^{n-1} B]``, shape (n, n m)."""
    A, B = _check_pair(A, B)
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return jnp.concatenate(blocks, axis=1)


def obsv(A: ArrayLike, C: ArrayLike) -> jax.Array:
    """Observability matrix ``[C; CA; ...; C A^{n-1}]``, shape (n p, n)."""
    C = jnp.atleast_2d(jnp.asarray(C))
    return ctrb(jnp.asarray(A).T, C.T).T


def _rank_report(M, tol: float | None = None) -> RankReport:
    s = jnp.linalg.svd(M, compute_uv=False)
    if tol is None:
        tol = s[0] * max(M.shape) * jnp.finfo(M.dtype).eps
    rank = jnp.sum(s > tol)
    return RankReport(M, rank, s[0] / s[-1])


def controllability(A: ArrayLike, B: ArrayLike, tol: float | None = None) -> RankReport:
    """Controllability matrix, its rank (SVD, numpy's default tolerance) and condition number."""
    return _rank_report(ctrb(A, B), tol)


def observability(A: ArrayLike, C: ArrayLike, tol: float | None = None) -> RankReport:
    """Observability matrix, its rank and condition number."""
    return _rank_report(obsv(A, C), tol)


def c2d(A: ArrayLike, B: ArrayLike, dt: ArrayLike) -> Linearization:
    """Zero-order-hold discretisation by one matrix exponential.

    ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]``, so that
    ``x_{k+1} = A_d x_k + B_d u_k`` is exact for inputs held over each period.
    Differentiable in ``A``, ``B`` and ``dt``.
    """
    A, B = _check_pair(A, B)
    n, m = B.shape
    top = jnp.concatenate([A, B], axis=1)
    M = jnp.concatenate([top, jnp.zeros((m, n + m), dtype=top.dtype)], axis=0)
    E = jax.scipy.linalg.expm(M * dt)
    return Linearization(E[:n, :n], E[:n, n:])


# ---------------------------------------------------------------- python-control interop


class StateSpaceMatrices(NamedTuple):
    """``(A, B, C, D)`` of a state-space model ``ẋ = A x + B u``, ``y = C x + D u``."""

    A: jax.Array
    B: jax.Array
    C: jax.Array
    D: jax.Array


def _concrete(name, M) -> np.ndarray:
    """``M`` as a real float64 numpy array; python-control works on numbers, not on traced values."""
    if is_traced(M):
        raise TypeError(
            f"{name} is traced: python-control works on concrete numbers, so call this outside jit, grad and vmap"
        )
    arr = np.asarray(M)
    if arr.dtype.kind == "c":
        raise ValueError(f"{name} must be real, got a complex array")
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a numeric array, got {type(M).__name__}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _timebase(dt):
    """0 (continuous) for ``None`` or 0, else a positive finite sampling period in s."""
    if dt is None:
        return 0
    if isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real) or not math.isfinite(dt) or dt < 0:
        raise ValueError(f"dt must be None (continuous time) or a positive sampling period in s, got {dt!r}")
    return float(dt) if dt > 0 else 0


def _labels(names, size):
    """``names`` as a list for python-control if they are ``size`` distinct strings, else None (its defaults)."""
    if names is None or isinstance(names, str):
        return None
    names = list(names)
    if len(names) != size or not all(isinstance(s, str) for s in names) or len(set(names)) != size:
        return None
    return names


def to_statespace(
    A: Any,
    B: ArrayLike | None = None,
    C: ArrayLike | None = None,
    D: ArrayLike | None = None,
    dt: float | None = None,
    *,
    x_eq: npt.ArrayLike | None = None,
    u_eq: npt.ArrayLike | None = None,
) -> control.StateSpace:
    """A ``control.StateSpace`` from matrices, a :class:`Linearization`, or a plant.

    Parameters
    ----------
    A : array, shape (n, n); or Linearization; or plant
        State matrix (with ``B``); a :class:`Linearization` is its ``(A, B)``.
        Or a plant: a :class:`~pendjax.plants.LinearPlant` gives its own
        matrices and names; any other plant is linearised by :func:`linearize`
        about ``x_eq``, ``u_eq``, with ``C = I`` (its outputs are its states,
        named as the plant names them) and ``D = 0``.
    B : array, shape (n, m), optional
        Input matrix; required with ``A`` a matrix, not given otherwise.
    C : array, shape (p, n), optional
        Output matrix (default: the plant's, else the identity); a vector (n,) is one output.
    D : array, shape (p, m), optional
        Feedthrough (default: the plant's, else zero); a scalar fills the matrix.
    dt : float, optional
        ``None`` (default): continuous time. With matrices, a positive ``dt``
        says they already are discrete time, ``x[k+1] = A x[k] + B u[k]``, as
        in ``control.ss(A, B, C, D, dt)``. A plant is continuous time, so
        ``dt`` samples it: the zero-order-hold model :func:`c2d` gives, as
        ``control.c2d(sys, dt, "zoh")`` does.
    x_eq, u_eq : array, optional
        Operating point of a nonlinear plant (default: upright at zero input);
        a linear plant is the same about every point.

    Returns
    -------
    control.StateSpace

    Raises
    ------
    TypeError
        For traced values (inside ``jit``, ``grad``, ``vmap``) and for
        non-numeric matrices.
    ValueError
        Naming the matrix, for a wrong shape or a non-finite or complex value;
        for a ``dt`` that is not a positive number; for ``B`` given with a
        plant or missing with a matrix; for ``x_eq``/``u_eq`` without a plant.
    """
    import control

    from .plants.linear_plant import LinearPlant

    dt = _timebase(dt)
    states = inputs = outputs = None
    plant = A if callable(getattr(A, "dynamics", None)) else None
    if plant is None and (x_eq is not None or u_eq is not None):
        raise ValueError("x_eq and u_eq are the operating point of a plant; A is not a plant")
    if plant is not None or isinstance(A, Linearization):
        if B is not None:
            raise ValueError(f"B must not be given with a {type(A).__name__}: it has its own")
    if isinstance(A, Linearization):
        A, B = A
    elif isinstance(plant, LinearPlant):
        plant.check()
        A, B = plant.A, plant.B
        own_outputs = C is None and D is None
        C = plant.C if C is None else C
        D = plant.D if D is None else D
        states, inputs = plant.state_names, plant.input_names
        outputs = (plant.output_names or (plant.state_names if plant.C is None else None)) if own_outputs else None
    elif plant is not None:
        A, B = linearize(plant, x_eq, u_eq)
        states = getattr(plant, "state_names", None)
        outputs = states if C is None else None
    elif B is None:
        raise ValueError("B must be given with a state matrix A (or pass a plant or a Linearization)")
    if plant is not None and dt:
        A, B = c2d(A, B, dt)
    A, B = (_concrete(name, M) for name, M in (("A", A), ("B", B)))
    if B.ndim == 1:
        B = B[:, None]
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be square (n, n), got shape {A.shape}")
    n = A.shape[0]
    if B.ndim != 2 or B.shape[0] != n:
        raise ValueError(f"B must have shape ({n}, m), got shape {B.shape}")
    m = B.shape[1]
    C = np.eye(n) if C is None else _concrete("C", C)
    if C.ndim == 1:
        C = C[None, :]
    if C.ndim != 2 or C.shape[1] != n:
        raise ValueError(f"C must have shape (p, {n}), got shape {C.shape}")
    p = C.shape[0]
    D = np.zeros((p, m)) if D is None else _concrete("D", D)
    if D.ndim == 0:
        D = np.full((p, m), float(D))
    if D.shape != (p, m):
        raise ValueError(f"D must have shape ({p}, {m}), got shape {D.shape}")
    labels = {
        k: v
        for k, v in (("states", _labels(states, n)), ("inputs", _labels(inputs, m)), ("outputs", _labels(outputs, p)))
        if v is not None
    }
    return control.ss(A, B, C, D, dt, **labels)


def from_statespace(sys: control.StateSpace) -> StateSpaceMatrices:
    """``(A, B, C, D)`` of a ``control.StateSpace`` as JAX arrays (its ``sys.dt`` says which timebase).

    For a pendjax plant of a continuous-time system, with its labels, see
    :meth:`pendjax.plants.LinearPlant.from_statespace`.

    Raises
    ------
    TypeError
        When ``sys`` is not a ``control.StateSpace``; a transfer function has
        no unique state, so realise it first (``control.ss(sys)``).
    """
    import control

    if not isinstance(sys, control.StateSpace):
        hint = " (realise a transfer function with control.ss(sys))" if isinstance(sys, control.LTI) else ""
        raise TypeError(f"sys must be a control.StateSpace{hint}, got {type(sys).__name__}")
    return StateSpaceMatrices(*(jnp.asarray(np.asarray(M, dtype=float)) for M in (sys.A, sys.B, sys.C, sys.D)))


def _gain_of(K, input, n):
    """``(gain, period)`` of a gain or of a state-feedback controller (a Sampled one has a period)."""
    if isinstance(K, (np.ndarray, jax.Array, list, tuple, numbers.Number)):
        return K, None
    period, law = getattr(K, "period", None), K
    # Sampled (and the adapter of duck-typed controllers) wrap the law that holds the gain.
    while getattr(law, "K", None) is None and getattr(law, "law", None) is not None:
        law = law.law
    gain = getattr(law, "K", None)
    if gain is None:
        raise TypeError(
            f"K must be a gain (m, n) or a state-feedback controller with a gain K "
            f"(pendjax.StateFeedback), got {type(K).__name__}"
        )
    # An observer-based law also holds a K, but its loop has the estimate's dynamics too: not this model.
    state = law.init(jnp.zeros(n)) if callable(getattr(law, "init", None)) else ()
    if jax.tree.leaves(state):
        raise TypeError(
            f"K ({type(law).__name__}) has an internal state (an observer, a filter); closed_loop "
            "exports static state feedback u = v - K x only"
        )
    if getattr(law, "x_ref", None) is not None and input == "u":
        raise ValueError(
            f"K ({type(law).__name__}) has a set point x_ref, which a loop driven by u leaves out: "
            "pass input='reference' to make the set point the loop's input"
        )
    return gain, period


def closed_loop(
    system: Any, K: Any, *, input: str = "u", x_eq: npt.ArrayLike | None = None, u_eq: npt.ArrayLike | None = None
) -> control.StateSpace:
    """The closed loop of state feedback ``u = v - K x`` (python-control's sign) as a ``control.StateSpace``.

    Parameters
    ----------
    system : control.StateSpace, plant, Linearization or (A, B)
        The open loop. A ``StateSpace`` is taken as it is, continuous or
        discrete time, with its outputs ``y = C x + D u``; anything else goes
        through :func:`to_statespace` (``x_eq``, ``u_eq`` linearise a
        nonlinear plant), so that the outputs are the states.
    K : array, shape (m, n) or (n,) for one input; or a controller
        A gain, or a state-feedback controller holding one (``K``), such as
        :class:`pendjax.StateFeedback`. A :class:`pendjax.Sampled` one of
        period ``T`` gives the sampled-data loop: the continuous plant held
        over ``T`` (:func:`c2d`) under ``u[k] = v[k] - K x[k]``, a discrete-time
        system with ``dt = T``, exact at the sampling instants as pendjax's
        rollout of that controller is. A controller's saturation is left out:
        this is the small-signal loop, valid while ``u`` stays inside its limits.
    input : {"u", "reference"}
        What drives the loop. ``"u"`` (default): ``v`` added to the feedback,
        ``u = v - K x``, the loop ``control.feedback(sys, K, sign=-1)`` builds
        for a ``sys`` whose outputs are its states; in a pendjax rollout it is
        a :class:`~pendjax.plants.LinearPlant`'s default (input) disturbance.
        ``"reference"``: a state set point ``r``, ``u = -K (x - r)``, as
        :class:`pendjax.StateFeedback`'s ``x_ref``; ``n`` inputs named
        ``<state>_ref``.
    x_eq, u_eq : array, optional
        Operating point, for a nonlinear plant.

    Returns
    -------
    control.StateSpace
        ``A - B K`` with input matrix ``B`` (or ``B K``), outputs
        ``(C - D K) x + D v`` (or ``+ D K r``), the open loop's timebase (or
        ``T``) and its state and output labels. Its poles are the eigenvalues
        of ``A - B K``.

    Raises
    ------
    TypeError
        For a transfer function (no unique state), a ``K`` that is neither
        a gain nor holds one, a controller with an internal state (an
        observer), and traced values.
    ValueError
        For a gain of the wrong shape, an unknown ``input``, a controller with
        a set point driven by ``u``, and a sampled controller on a
        discrete-time system.
    """
    import control

    if input not in ("u", "reference"):
        raise ValueError(f"input must be 'u' or 'reference', got {input!r}")
    if isinstance(system, control.StateSpace):
        if x_eq is not None or u_eq is not None:
            raise ValueError("x_eq and u_eq linearise a plant; system is a StateSpace already")
        sys = system
    elif isinstance(system, control.LTI):
        raise TypeError(
            f"system must be a control.StateSpace (realise a transfer function with control.ss(sys)), "
            f"a plant or (A, B); got {type(system).__name__}"
        )
    elif isinstance(system, tuple):
        if x_eq is not None or u_eq is not None:
            raise ValueError("x_eq and u_eq linearise a plant; system is (A, B) matrices")
        sys = to_statespace(*system)
    else:
        sys = to_statespace(system, x_eq=x_eq, u_eq=u_eq)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C, sys.D))
    n, m = B.shape
    gain, period = _gain_of(K, input, n)
    gain = _concrete("K", gain)
    if gain.ndim == 1 and m == 1:
        gain = gain[None, :]
    if gain.shape != (m, n):
        raise ValueError(
            f"K must have shape ({m}, {n}) for a system of {n} states and {m} inputs, got shape {gain.shape}"
        )
    dt = sys.dt
    if period is not None:
        if sys.isdtime(strict=True):
            raise ValueError(
                f"K is a sampled controller (period {period} s) and system is discrete time already "
                f"(dt = {sys.dt}); give the continuous-time system, or the gain alone"
            )
        A, B = (np.asarray(M, dtype=float) for M in c2d(A, B, period))
        dt = float(period)
    if input == "u":
        B_cl, D_cl, inputs = B, D, list(sys.input_labels)
    else:
        B_cl, D_cl, inputs = B @ gain, D @ gain, [f"{s}_ref" for s in sys.state_labels]
    return control.ss(
        A - B @ gain,
        B_cl,
        C - D @ gain,
        D_cl,
        dt,
        states=list(sys.state_labels),
        inputs=inputs,
        outputs=list(sys.output_labels),
    )
