"""The closed-loop rollout: one ``lax.scan`` over integration steps, and :func:`simulate`."""

from __future__ import annotations

import collections
import warnings
import weakref
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt

from .. import fastmath
from .._pytree import _node_types, filter_jit, is_dynamic, is_frozen, is_traced, tracing
from .checks import (
    TrajectoryTooLarge,
    as_state,
    check_flag,
    check_memory,
    check_save_every,
    check_single,
    check_t0,
    member_violations,
    resolve,
    valid_flags,
)
from .integrators import Integrator, as_integrator
from .trajectory import Trajectory

__all__ = ["simulate"]


def cast(tree: Any, dtype: Any) -> Any:
    """Floating leaves of ``tree`` as ``dtype``; integer, bool and non-array leaves as they are."""

    def one(leaf):
        if not is_dynamic(leaf):
            return leaf
        leaf = jnp.asarray(leaf)
        return leaf.astype(dtype) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf

    return jax.tree.map(one, tree)


def rollout(
    plant: Any,
    controller: Any,
    x0: jax.Array,
    disturbance: Any,
    t0: float | jax.Array,
    *,
    dt: float,
    n_steps: int,
    method: Integrator | str,
    checkpoint: bool,
    save_every: int = 1,
    poison: bool = True,
) -> Trajectory:
    """The scan itself: no checks, traceable and vmappable.

    ``controller`` follows :class:`~pendjax.controllers.Controller`. ``method``: an integrator object
    (:mod:`~pendjax.sim.integrators`; a name is parsed). ``poison``: make the states NaN where a traced
    parameter is outside its constraint (:func:`poison_if_invalid`); False where the caller has checked the
    values already.
    """
    step = as_integrator(method).step
    if poison:
        x0 = poison_if_invalid(x0, plant, controller, disturbance)
    z0 = controller.init(x0)
    sampled = controller.period is not None
    hold = int(round(controller.period / dt)) if sampled else 1

    def advance(carry, k):
        """One integration step; returns the new carry and the input applied over it."""
        x, z, u_held = carry
        t = t0 + k * dt
        # Disturbances are held over each step at their midpoint value, so a
        # pulse covering whole steps has exactly its nominal area.
        d = disturbance(t + 0.5 * dt)
        if sampled:
            u, z = jax.lax.cond(k % hold == 0, lambda: controller.update(t, x, z), lambda: (u_held, z))
            x, _ = step(lambda tt, xx: (plant.dynamics(xx, u, d), None), t, x, dt)
            return (x, z, u), u

        def f(tt, y):
            xx, zz = y
            u = controller.output(tt, xx, zz)
            return (plant.dynamics(xx, u, d), controller.derivative(tt, xx, zz, u)), u

        (x, z), u = step(f, t, (x, z), dt)
        return (x, z, u), u

    u_shape = jax.eval_shape(lambda: controller.update(t0, x0, z0)[0] if sampled else controller.output(t0, x0, z0))
    u0 = jnp.zeros(u_shape.shape, u_shape.dtype)
    xs, us = recorded_scan(advance, (x0, z0, u0), n_steps, save_every, checkpoint, lambda carry: carry[0], u0)
    n_records = n_steps // save_every
    xs = jnp.concatenate([x0[None], xs], axis=0)
    us = jnp.reshape(us, (n_records, -1))
    ts = t0 + jnp.arange(n_records + 1, dtype=xs.dtype) * (dt * save_every)
    return Trajectory(ts=ts, xs=xs, us=us)


def recorded_scan(
    advance: Callable[[Any, jax.Array], tuple[Any, Any]],
    carry: Any,
    n_steps: int,
    save_every: int,
    checkpoint: bool,
    record: Callable[[Any], Any],
    u0: Any = None,
) -> tuple[Any, Any]:
    """``n_steps`` of ``advance(carry, k) -> (carry, u)`` in one ``lax.scan``, recording every ``save_every``-th.

    Returns ``(records, us)``, stacked over the ``n_steps / save_every`` intervals: ``record(carry)`` at the end
    of each interval and the ``u`` of its first step. Each interval (``jax.checkpoint``-ed when ``checkpoint``)
    is one inner scan over all its steps, the first step's ``u`` kept in the carry, so the step appears once in
    the program (peeling the first step out of the inner scan doubled the program, and its compile time, for
    ``save_every > 1``). ``u0``: an array shaped as ``u`` (the carry's initial value there; default from
    ``jax.eval_shape``).
    """

    def interval(carry, j):
        if save_every == 1:
            carry, u = advance(carry, j)
            return carry, (record(carry), u)
        start = j * save_every

        def one(c, k):
            c, u_first = c
            c, u = advance(c, k)
            return (c, jax.tree.map(lambda new, old: jnp.where(k == start, new, old), u, u_first)), None

        first = u0
        if first is None:
            shapes = jax.eval_shape(lambda c: advance(c, jnp.asarray(0))[1], carry)
            first = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
        (carry, u_first), _ = jax.lax.scan(one, (carry, first), start + jnp.arange(save_every))
        return carry, (record(carry), u_first)

    if checkpoint:
        interval = jax.checkpoint(interval)
    _, (records, us) = jax.lax.scan(interval, carry, jnp.arange(n_steps // save_every))
    return records, us


def poison_if_invalid(
    x0: jax.Array, plant: Any, controller: Any, disturbance: Any, batch: int | None = None
) -> jax.Array:
    """``x0`` made NaN where a traced parameter is outside its constraint (:func:`~pendjax.sim.checks.valid_flags`).

    At the Python boundary such a value is an error; inside a trace there is
    no value to check, and a NaN trajectory is a flag the caller can read
    where a negative mass would give a plausible-looking one. ``batch``: the
    component layout, whose ``x0`` is (B, n) and whose plant and disturbance
    parameters are per member.
    """
    ok = valid_flags((plant, disturbance), batch)
    shared = valid_flags(controller)
    ok = shared if ok is None else (ok if shared is None else ok & shared)
    if ok is None:
        return x0
    return jnp.where(ok[..., None] if jnp.ndim(ok) else ok, x0, jnp.nan)


def cast_and_run(
    run: Callable[..., Trajectory], dtype: Any, args: tuple, fast_math: tuple, flag_finite: bool = True, **kw: Any
) -> tuple[Trajectory, jax.Array | None]:
    """Cast to the rollout dtype inside the trace (free there, a dispatch per leaf outside) and flag non-finite results.

    ``fast_math`` (:func:`pendjax.fastmath.switches`) is part of the compilation key, so switching
    :func:`pendjax.fastmath.set_fast_trig` or ``set_fast_smooth`` retraces instead of reusing a stale program.
    ``flag_finite=False`` leaves the flag out of the program (None in its place), for a caller that reads the
    trajectory on the host anyway.
    """
    with fastmath.switched(fast_math):
        traj = run(*cast(args, dtype), **kw)
    return traj, (jnp.all(traj.is_finite()) if flag_finite else None)


#: Static keyword arguments of the jitted rollouts.
STATIC = ("dtype", "dt", "n_steps", "method", "checkpoint", "save_every", "fast_math")

# Filter semantics: array and number leaves of the plant, controller and
# disturbance are traced, all other leaves (functions, strings) are static.
_simulate_jit = filter_jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: cast_and_run(
        rollout, dtype, (plant, controller, x0, disturbance, t0), **kw
    ),
    static_argnames=STATIC,
)


# The eager fast path. jit's own dispatch converts every Python-number leaf of the plant and controller to a
# device array on every call (tens of microseconds each), and the filter's partition walks the trees in
# Python. Objects whose leaves are all arrays or numbers (pendjax's own, most users') are converted once and
# remembered by identity (they are immutable), and go to a plain jit keyed on their node types: PyTreeDef
# equality ignores the types of registered dataclasses (a Pulse equals an Impulse with the same fields).
#
# Where the values were checked on the host (not inside a trace, every constrained parameter within its
# constraint, :func:`prepared`) the program needs no poison of invalid parameters (``poison=False``), and on
# a CPU, where the trajectory is in host memory already, no finiteness flag either (``flag_finite=False``:
# :func:`run_guarded` reads the trajectory instead). The same rollout with the same results; without them
# the program compiles about a third faster, and its compilation is most of a first simulate in a fresh
# process (issue 26).
_simulate_plain = jax.jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, node_types, poison, flag_finite, **kw: cast_and_run(
        rollout, dtype, (plant, controller, x0, disturbance, t0), flag_finite=flag_finite, poison=poison, **kw
    ),
    static_argnames=STATIC + ("node_types", "poison", "flag_finite"),
)

#: Rollout dtypes for which :func:`_valid` stands in for the program's own test of the parameters.
_HOST_CHECKED_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))

#: id(obj) -> [weakref(obj), obj with device-array leaves, node types, valid (:func:`_valid`), value key or None
#: (:func:`_value_key`)]; frozen objects with all-dynamic leaves.
_PREPARED: dict = {}


def prepared(obj: Any) -> tuple[Any, tuple, bool] | None:
    """``(obj with its number leaves as device arrays, its node types, valid)``, remembered; None if a leaf is
    static. ``valid``: every constrained parameter holds (:func:`_valid`)."""
    entry = _PREPARED.get(id(obj))
    if entry is not None and entry[0]() is obj:
        return entry[1], entry[2], entry[3]
    leaves, treedef = jax.tree.flatten(obj)
    if not all(is_dynamic(leaf) for leaf in leaves) or any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
        return None
    # device_put, not jnp.asarray: the latter compiles a small program per shape on its first use (a fresh
    # process paid for that on its first simulate).
    with jax.ensure_compile_time_eval():  # inside a user's jit too: concrete arrays, never its tracers
        converted = (treedef.unflatten(jax.device_put(leaves)), _node_types(treedef), _valid(obj))  # type: ignore[attr-defined]  # jax.tree.flatten's PyTreeDef is opaque to mypy
    if not is_frozen(obj):  # a mutable object may change between calls: converted every call
        return converted
    key = id(obj)
    try:
        ref = weakref.ref(obj, lambda _: _PREPARED.pop(key, None))
    except TypeError:  # no weak references (__slots__): converted every call
        return converted
    if len(_PREPARED) > 4096:
        _PREPARED.clear()
    _PREPARED[key] = [ref, *converted, None]
    return converted


def _valid(obj) -> bool:
    """Whether every constrained parameter of ``obj`` holds, tested in numpy: what :func:`poison_if_invalid`
    tests in the program (a value it cannot test, such as a string, counts as not valid: the program keeps
    its poison then).

    The program tests the values cast to the rollout's dtype, so they are tested here as given and cast to
    float32 as well (a tiny positive mass is 0 in float32): valid for a float32 or float64 rollout.
    """

    def as_float32(leaf):
        arr = np.asarray(leaf) if is_dynamic(leaf) else None
        return arr.astype(np.float32) if arr is not None and arr.dtype.kind == "f" else leaf

    try:
        with np.errstate(all="ignore"):
            return not member_violations(obj) and not member_violations(jax.tree.map(as_float32, obj))
    except Exception:  # a value numpy cannot test: leave it to the program
        return False


#: How many programs with folded parameters (``simulate(..., fold_parameters=True)``) are kept, least
#: recently used dropped first.
FOLDED_PROGRAMS = 32

#: key (the values of the plant, controller and disturbance, and the static arguments) -> program.
_FOLDED: collections.OrderedDict = collections.OrderedDict()


def _value_key(obj, original):
    """A hashable key of a pytree whose leaves are all arrays (its structure, node types and leaf bytes), and
    the tree with numpy leaves. ``original``: the user's object; a frozen one's key is remembered in its
    :data:`_PREPARED` entry (its values cannot change)."""
    entry = _PREPARED.get(id(original))
    if entry is not None and entry[0]() is original and entry[4] is not None:
        return entry[4]
    leaves, treedef = jax.tree.flatten(obj)
    arrays = [np.asarray(leaf) for leaf in leaves]
    result = (
        (treedef, _node_types(treedef), tuple((a.dtype.str, a.shape, a.tobytes()) for a in arrays)),
        treedef.unflatten(arrays),
    )
    if entry is not None and entry[0]() is original:
        entry[4] = result
    return result


def folded(
    objects: Sequence[Any], originals: Sequence[Any], x0: jax.Array, static: dict[str, Any]
) -> Callable[[jax.Array, float | jax.Array], tuple[Trajectory, jax.Array | None]]:
    """The rollout compiled with these objects' values as constants: ``(x0, t0) -> (Trajectory, finite)``.

    With the parameters as arguments, XLA on the CPU threads them through the loop and, at batch 1, runs the
    loop body as separate kernels (about 1 µs a step for the 000 cart-rod); with them as constants it folds
    them and runs the whole loop as one small kernel (0.15 µs a step), which is what a user's ``jit``
    closing over the plant gets. Programs are keyed on the values (not the objects), so a mutable object
    changed between calls gets a new program. Folding changes the order of a few roundings: results agree
    with the unfolded program to a few ulp per step, not bit for bit.
    """
    keys, consts = zip(*(_value_key(obj, original) for obj, original in zip(objects, originals)))
    key = keys + (x0.shape, x0.dtype.str, tuple(sorted(static.items(), key=lambda kv: kv[0])))
    program = _FOLDED.get(key)
    if program is not None:
        _FOLDED.move_to_end(key)
        return program
    plant_c, controller_c, disturbance_c = consts  # numpy leaves: constants of the traced program
    kw = dict(static)
    dtype = kw.pop("dtype")
    program = jax.jit(
        lambda x0_, t0_: cast_and_run(rollout, dtype, (plant_c, controller_c, x0_, disturbance_c, t0_), **kw)
    )
    _FOLDED[key] = program
    while len(_FOLDED) > FOLDED_PROGRAMS:
        _FOLDED.popitem(last=False)
    return program


def run_guarded(where: str, program: Callable[..., tuple[Trajectory, Any]], *args: Any, **kw: Any) -> Trajectory:
    """Run a compiled rollout and read its finiteness flag; XLA running out of memory becomes a clear
    :class:`~pendjax.sim.checks.TrajectoryTooLarge` with a hint, never a hang or a raw runtime error."""
    try:
        traj, finite = program(*args, **kw)
        if finite is None:  # a program without the flag (checked values, on a CPU): read the trajectory here
            finite = bool(np.all(np.isfinite(np.asarray(traj.xs))) and np.all(np.isfinite(np.asarray(traj.us))))
        warn_if_not_finite(finite, stacklevel=4)
    except jax.errors.JaxRuntimeError as e:
        if "RESOURCE_EXHAUSTED" not in str(e) and "out of memory" not in str(e).lower():
            raise
        raise TrajectoryTooLarge(
            f"{where}: the device ran out of memory (n_steps = {kw.get('n_steps')}, save_every = "
            f"{kw.get('save_every')}); record fewer states with save_every, or split the batch into chunks "
            f"(pendjax.robust.evaluate_batch(..., chunk_size=...)). XLA said: {str(e)[:300]}"
        ) from None
    return traj


def warn_if_not_finite(finite: bool | jax.Array, stacklevel: int = 3) -> None:
    if not is_traced(finite) and not bool(finite):
        warnings.warn(
            "simulate: the trajectory contains NaN or Inf (the closed loop diverged, or a "
            "parameter is out of range); check Trajectory.is_finite()",
            RuntimeWarning,
            stacklevel=stacklevel,
        )


def simulate(
    plant: Any,
    controller: Any,
    x0: npt.ArrayLike,
    *,
    duration: float | None = None,
    n_steps: int | None = None,
    dt: float = 1e-3,
    disturbance: Callable[[Any], Any] | None = None,
    t0: float = 0.0,
    method: Integrator | str = "rk4",
    checkpoint: bool = False,
    save_every: int = 1,
    dtype: Any = None,
    fold_parameters: bool = False,
) -> Trajectory:
    """Simulate one closed loop ``ẋ = f(x, u, d(t))``.

    Parameters
    ----------
    plant : plant
        The simulated plant: any object following the plant protocol
        (:func:`pendjax.plants.describe`); its parameters may differ from the
        model the controller was designed on.
    controller : controller
        Any object following the controller protocol
        (:func:`pendjax.controllers.as_controller`). Continuous
        (``period is None``: the law is evaluated at every integrator stage,
        its internal state integrated with the plant) or sampled (zero-order
        hold over ``period``, a whole number of steps).
    x0 : array-like, shape (n,)
        Initial state: a list, tuple, numpy or JAX array of real numbers
        (integers are converted to the rollout's dtype).
    duration, n_steps
        Horizon: exactly one of them (``duration`` in s is rounded to whole
        steps).
    dt : float
        Integration step in s (static; a Python, numpy or concrete 0-d JAX scalar).
    disturbance : signal, optional
        Exogenous input ``d(t)`` (any callable of t, e.g. :class:`pendjax.Pulse`),
        held over each step at its midpoint value.
    t0 : float
        Initial time in s.
    method : integrator or {"rk4", "euler"}
        The integrator: :class:`~pendjax.sim.RK4` (``"rk4"``),
        :class:`~pendjax.sim.Euler` (``"euler"``), or any hashable object with
        a ``step(f, t, y, dt) -> (y_next, aux)`` method
        (:mod:`pendjax.sim.integrators`). A name is parsed once into the
        object; ``"rk4"`` and ``RK4()`` give the same program.
    checkpoint : bool
        Rematerialise each recorded interval in reverse mode
        (``jax.checkpoint``): less memory for gradients of long rollouts,
        slightly more compute.
    save_every : int
        Record every ``save_every``-th state (it must divide the number of
        steps); ``us`` then holds the input of the first step of each
        recorded interval. ``save_every = n_steps`` keeps only the initial and
        final states: large batches then need no memory for the trajectory.
    dtype : dtype, optional
        Floating dtype of the rollout; parameters and ``x0`` are cast to it.
        Default: ``x0``'s dtype (float64 when x64 is enabled).
    fold_parameters : bool
        Compile the values of the plant, controller and disturbance into the
        program as constants, as a ``jit`` closing over them would. At batch 1
        on a CPU the call then runs several times faster (0.6 against 2.4 ms
        for 2000 steps of the 000 cart-rod, docs/benchmarks.md); each new set of
        values compiles a new program (the last ``FOLDED_PROGRAMS`` are kept),
        so it pays for repeated calls with the same objects, not for sweeps.
        Results agree with the default to a few ulp per step, not bit for bit
        (XLA orders a few roundings differently around constants). Ignored
        inside ``jit`` (a traced state, time or parameter), where the objects
        are traced or already constants.

    Returns
    -------
    Trajectory
        ``ts`` (T+1,), ``xs`` (T+1, n), ``us`` (T, m), with
        ``T = n_steps / save_every``.

    Notes
    -----
    Pytrees pass with filter semantics: array and number leaves are traced,
    every other leaf (an activation function, a string) is static, so an
    ``equinox`` module works as a controller as it is.

    A hard saturation or switch makes the closed-loop vector field
    non-smooth; in the steps that straddle a kink RK4 loses its fourth order
    (about 1e-5 relative at 1 ms on the fast 000 rod, against 1e-7 and better
    on smooth loops). Sampled controllers do not suffer from it: their input
    is constant over every step.

    Raises
    ------
    ValueError
        Before anything compiles, naming the argument: a wrong ``x0`` shape or
        a non-finite or non-numeric one, a ``dt``/``duration``/``n_steps``
        that is not a positive number (numpy and 0-d JAX scalars pass), a
        duration shorter than a step, a plant, controller or disturbance
        parameter outside its range, an object that is not a plant, a
        controller or a signal, a controller that does not fit the plant, a
        controller period that is not a multiple of ``dt``, a ``dtype`` that
        is not floating.
    TrajectoryTooLarge
        (a ``MemoryError`` and a ``ValueError``) when the recorded trajectory
        would not fit in the memory available, with a hint (``save_every``,
        chunks); also when XLA itself runs out of memory.

    Warns
    -----
    StepSizeWarning
        When ``dt`` is beyond the integrator's stability limit for the loop's
        fastest linear mode at upright (RK4: ``|λ| dt > 2.785``).
    RuntimeWarning
        When the result is not finite (outside ``jit``).

    Notes
    -----
    Inside ``jit``/``vmap``/``grad`` only the static checks (shapes, counts,
    memory) run; a parameter outside its constraint then makes the whole
    trajectory NaN, so ``Trajectory.is_finite()`` is the flag to read.
    """
    controller, n_steps, dt, disturbance, dtype = resolve(controller, x0, duration, n_steps, dt, disturbance, dtype)
    x0 = as_state(x0)
    check_t0(t0)
    integrator = as_integrator(method)
    info = check_single(plant, controller, x0, dt, n_steps, integrator, disturbance)
    save_every = check_save_every(save_every, n_steps)
    checkpoint = check_flag(checkpoint, "checkpoint")
    fold_parameters = check_flag(fold_parameters, "fold_parameters")
    check_memory("simulate", n_steps, save_every, info.state_dim, info.input_dim, dtype)
    static = dict(
        dtype=dtype,
        dt=dt,
        n_steps=n_steps,
        method=integrator,
        checkpoint=checkpoint,
        save_every=save_every,
        fast_math=fastmath.switches(),
    )
    if not isinstance(x0, jax.Array):
        # as_state gave a numpy array; integer states are cast here (the scan's carry must be floating), and
        # device_put does not compile anything, unlike jnp.asarray and astype on a device array.
        x0 = jax.device_put(x0 if np.issubdtype(x0.dtype, np.floating) else x0.astype(dtype))
    # x0 is an array here; device_put returns Any, which mypy reads as x0's declared type (hence the ignores).
    if not jnp.issubdtype(x0.dtype, jnp.floating):  # type: ignore[union-attr]  # integer states: the scan's carry must be floating
        x0 = x0.astype(dtype)  # type: ignore[union-attr]
    parts = [prepared(obj) for obj in (plant, controller, disturbance)]
    if fold_parameters and not any(
        is_traced(leaf) for leaf in jax.tree.leaves((x0, t0, plant, controller, disturbance))
    ):
        if not all(p is not None for p in parts):
            raise ValueError(
                "fold_parameters=True needs a plant, controller and disturbance whose leaves are all "
                "numbers or arrays (a static leaf such as a function cannot be folded)"
            )
        program = folded([p[0] for p in parts], (plant, controller, disturbance), x0, static)  # type: ignore[index,arg-type]  # every part is given (checked just above)
        return run_guarded("simulate", lambda x, t, **_: program(x, t), x0, t0, n_steps=n_steps, save_every=save_every)
    if all(p is not None for p in parts):
        (plant, types_p, ok_p), (controller, types_c, ok_c), (disturbance, types_d, ok_d) = parts  # type: ignore[misc]  # every part is given
        checked = (
            ok_p
            and ok_c
            and ok_d
            and np.dtype(dtype) in _HOST_CHECKED_DTYPES
            and not is_traced(x0, t0)
            and not tracing()
        )
        return run_guarded(
            "simulate",
            _simulate_plain,
            plant,
            controller,
            x0,
            disturbance,
            t0,
            node_types=(types_p, types_c, types_d),
            poison=not checked,
            flag_finite=not (checked and jax.default_backend() == "cpu"),
            **static,
        )
    return run_guarded("simulate", _simulate_jit, plant, controller, x0, disturbance, t0, **static)
