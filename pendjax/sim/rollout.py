"""Closed-loop rollouts with ``lax.scan``: continuous or sampled control, disturbances, batches."""

from __future__ import annotations

import math
import warnings
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .. import fastmath
from .._pytree import is_traced, pytree_dataclass
from ..controllers.base import Controller
from ..plants.base import Plant
from .disturbances import Disturbance, NoDisturbance
from .integrators import INTEGRATORS

__all__ = ["Trajectory", "simulate", "simulate_batch", "n_steps_for"]


@pytree_dataclass
class Trajectory:
    """A simulated closed-loop trajectory.

    Attributes
    ----------
    ts : array, shape (T+1,)
        Times in s, ``t0 + k dt``.
    xs : array, shape (T+1, n)
        States; ``xs[0]`` is the initial state.
    us : array, shape (T, m)
        Inputs applied over each step (for a continuous law: its value at
        the start of the step; for a sampled law: the held value).

    Batched rollouts add leading batch axes to each field.
    """

    ts: jax.Array
    xs: jax.Array
    us: jax.Array

    def is_finite(self) -> jax.Array:
        """True where the whole trajectory (states and inputs) is finite; reduces over time."""
        return jnp.all(jnp.isfinite(self.xs), axis=(-2, -1)) & jnp.all(jnp.isfinite(self.us), axis=(-2, -1))

    @property
    def final_state(self) -> jax.Array:
        """``xs[..., -1, :]``."""
        return self.xs[..., -1, :]


def n_steps_for(duration: float, dt: float) -> int:
    """Number of steps of size ``dt`` covering ``duration`` (rounded to the nearest, at least 1)."""
    return max(1, int(round(duration / dt)))


def _cast(tree, dtype):
    def cast(leaf):
        leaf = jnp.asarray(leaf)
        return leaf.astype(dtype) if jnp.issubdtype(leaf.dtype, jnp.floating) else leaf

    return jax.tree.map(cast, tree)


def _check_inputs(plant, controller, x0, dt, n_steps, method, disturbance):
    if not isinstance(plant, Plant):
        raise ValueError(f"plant must be a pendjax Plant, got {type(plant).__name__}")
    if not isinstance(controller, Controller):
        raise ValueError(f"controller must be a pendjax Controller, got {type(controller).__name__}")
    if not isinstance(disturbance, Disturbance):
        raise ValueError(f"disturbance must be a pendjax Disturbance or None, got {type(disturbance).__name__}")
    if method not in INTEGRATORS:
        raise ValueError(f"method must be one of {sorted(INTEGRATORS)}, got {method!r}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    if np.shape(x0) != (plant.state_dim,):
        raise ValueError(
            f"x0 must have shape ({plant.state_dim},) for {type(plant).__name__} "
            f"{plant.state_names}, got shape {np.shape(x0)}"
        )
    if not is_traced(x0) and not np.all(np.isfinite(np.asarray(x0))):
        raise ValueError(f"x0 must be finite, got {np.asarray(x0)}")
    plant.check()
    controller.check()
    _check_controller_fits(plant, controller, x0)
    if controller.period is not None:
        ratio = controller.period / dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(
                f"controller period {controller.period} s must be a whole multiple of dt = {dt} s"
            )


def _structure_key(plant, controller):
    """What the fit check depends on: the types, tree structures and leaf shapes, not the values."""
    def avals(tree):
        leaves, treedef = jax.tree.flatten(tree)
        return treedef, tuple((getattr(leaf, "shape", ()), str(getattr(leaf, "dtype", type(leaf)))) for leaf in leaves)

    return type(plant), avals(plant), avals(controller)


_FITS_CHECKED: set = set()


def _check_controller_fits(plant, controller, x0):
    """Trace the controller once on the plant's state shape: a mismatch is a clear error here, not deep in a scan.

    A structure that passed is remembered, so repeated calls with new values do not pay for the trace again.
    """
    try:
        key = _structure_key(plant, controller)
        hash(key)
    except TypeError:  # an unhashable static field: check every time
        key = None
    if key is not None and key in _FITS_CHECKED:
        return
    _check_controller_fits_uncached(plant, controller, x0)
    if key is not None:
        if len(_FITS_CHECKED) > 4096:
            _FITS_CHECKED.clear()
        _FITS_CHECKED.add(key)


def _check_controller_fits_uncached(plant, controller, x0):
    x = jax.ShapeDtypeStruct((plant.state_dim,), jnp.result_type(float))

    def first_input(x):
        z = controller.init(x)
        return controller.update(0.0, x, z)[0] if controller.period is not None else controller.output(0.0, x, z)

    try:
        u = jax.eval_shape(first_input, x)
    except (TypeError, ValueError, IndexError) as e:
        raise ValueError(
            f"controller {type(controller).__name__} does not fit {type(plant).__name__} "
            f"(state of shape ({plant.state_dim},)): {e}"
        ) from None
    if u.shape not in ((plant.input_dim,), ()):
        raise ValueError(
            f"controller {type(controller).__name__} returns an input of shape {u.shape}; "
            f"{type(plant).__name__} takes ({plant.input_dim},)"
        )


def _rollout(plant, controller, x0, disturbance, t0, *, dt, n_steps, method, checkpoint, save_every=1):
    """The scan itself; no checks, traceable and vmappable."""
    step = INTEGRATORS[method]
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

    def chunk(carry, j):
        """``save_every`` steps; records the state at the end and the input of the first step."""
        carry, u_first = advance(carry, j * save_every)
        if save_every > 1:
            carry, _ = jax.lax.scan(lambda c, k: (advance(c, k)[0], None), carry,
                                    j * save_every + jnp.arange(1, save_every))
        return carry, (carry[0], u_first)

    if checkpoint:
        chunk = jax.checkpoint(chunk)
    u_shape = jax.eval_shape(lambda: controller.update(t0, x0, z0)[0] if sampled else controller.output(t0, x0, z0))
    u0 = jnp.zeros(u_shape.shape, u_shape.dtype)
    n_records = n_steps // save_every
    _, (xs, us) = jax.lax.scan(chunk, (x0, z0, u0), jnp.arange(n_records))
    xs = jnp.concatenate([x0[None], xs], axis=0)
    us = jnp.reshape(us, (n_records, -1))
    ts = t0 + jnp.arange(n_records + 1, dtype=xs.dtype) * (dt * save_every)
    return Trajectory(ts=ts, xs=xs, us=us)


def _cast_and_run(run, dtype, args, fast_trig, **kw):
    """Cast to the rollout dtype inside the trace (free there, a dispatch per leaf outside) and flag non-finite results.

    ``fast_trig`` is part of the compilation key, so switching
    :func:`pendjax.fastmath.set_fast_trig` retraces instead of reusing a stale program.
    """
    with fastmath.fast_trig(fast_trig):
        traj = run(*_cast(args, dtype), **kw)
    return traj, jnp.all(traj.is_finite())


_STATIC = ("dtype", "dt", "n_steps", "method", "checkpoint", "save_every", "fast_trig")
_simulate_jit = jax.jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: _cast_and_run(
        _rollout, dtype, (plant, controller, x0, disturbance, t0), **kw),
    static_argnames=_STATIC,
)


def _prepare(plant, controller, x0, duration, n_steps, dt, disturbance, dtype):
    if (duration is None) == (n_steps is None):
        raise ValueError("give exactly one of duration (s) and n_steps")
    if duration is not None:
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be a positive number of seconds, got {duration!r}")
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        n_steps = n_steps_for(duration, dt)
    disturbance = NoDisturbance() if disturbance is None else disturbance
    if dtype is None:
        dtype = jnp.result_type(jnp.asarray(x0).dtype, float)
    return n_steps, disturbance, jnp.dtype(dtype)


def _warn_if_not_finite(finite):
    if not is_traced(finite) and not bool(finite):
        warnings.warn(
            "simulate: the trajectory contains NaN or Inf (the closed loop diverged, or a "
            "parameter is out of range); check Trajectory.is_finite()",
            RuntimeWarning,
            stacklevel=3,
        )


def simulate(
    plant: Plant,
    controller: Controller,
    x0,
    *,
    duration: Optional[float] = None,
    n_steps: Optional[int] = None,
    dt: float = 1e-3,
    disturbance: Optional[Disturbance] = None,
    t0: float = 0.0,
    method: str = "rk4",
    checkpoint: bool = False,
    save_every: int = 1,
    dtype: Any = None,
) -> Trajectory:
    """Simulate one closed loop ``ẋ = f(x, u, d(t))``.

    Parameters
    ----------
    plant : Plant
        The simulated plant (its parameters may differ from the model the
        controller was designed on).
    controller : Controller
        Continuous (``period is None``: the law is evaluated at every
        integrator stage, its internal state integrated with the plant) or
        sampled (zero-order hold over ``period``, a whole number of steps).
    x0 : array, shape (n,)
        Initial state.
    duration, n_steps
        Horizon: exactly one of them (``duration`` in s is rounded to whole
        steps).
    dt : float
        Integration step in s (static).
    disturbance : Disturbance, optional
        Exogenous input ``d(t)``, held over each step at its midpoint value.
    t0 : float
        Initial time in s.
    method : {"rk4", "euler"}
        Integrator.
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

    Returns
    -------
    Trajectory
        ``ts`` (T+1,), ``xs`` (T+1, n), ``us`` (T, m), with
        ``T = n_steps / save_every``.

    Notes
    -----
    A hard saturation or switch makes the closed-loop vector field
    non-smooth; in the steps that straddle a kink RK4 loses its fourth order
    (about 1e-5 relative at 1 ms on the fast 000 rod, against 1e-7 and better
    on smooth loops). Sampled controllers do not suffer from it: their input
    is constant over every step.

    Raises
    ------
    ValueError
        For a wrong ``x0`` shape, non-positive ``dt``/``duration``, an invalid
        plant parameter, or a controller period that is not a multiple of
        ``dt``. Inside ``jit`` only static checks run; outside it, a
        non-finite result is reported with a ``RuntimeWarning``.
    """
    n_steps, disturbance, dtype = _prepare(plant, controller, x0, duration, n_steps, dt, disturbance, dtype)
    _check_inputs(plant, controller, x0, dt, n_steps, method, disturbance)
    _check_save_every(save_every, n_steps)
    traj, finite = _simulate_jit(
        plant, controller, x0, disturbance, t0, dtype=dtype, dt=float(dt), n_steps=int(n_steps), method=method,
        checkpoint=checkpoint, save_every=int(save_every), fast_trig=fastmath.fast_trig_enabled(),
    )
    _warn_if_not_finite(finite)
    return traj


def simulate_batch(
    plant: Plant,
    controller: Controller,
    x0,
    *,
    plant_axis: Optional[int] = None,
    controller_axis: Optional[int] = None,
    x0_axis: Optional[int] = 0,
    disturbance: Optional[Disturbance] = None,
    disturbance_axis: Optional[int] = None,
    duration: Optional[float] = None,
    n_steps: Optional[int] = None,
    dt: float = 1e-3,
    t0: float = 0.0,
    method: str = "rk4",
    checkpoint: bool = False,
    save_every: int = 1,
    dtype: Any = None,
    shard: Optional[bool] = None,
    layout: str = "auto",
) -> Trajectory:
    """Simulate a batch of closed loops in one vectorised call (``vmap``), split over the local devices.

    Each of ``plant``, ``controller``, ``x0`` and ``disturbance`` is either
    shared (axis ``None``) or batched along the given axis, as for
    ``jax.vmap``'s ``in_axes``; build batched pytrees with
    :func:`pendjax.stack`. For the plant and the disturbance, whose
    parameters are scalars, a 0-d field is shared by the whole batch, so
    ``plant.replace(m=masses)`` batches the mass alone; a batched controller
    must be batched in every leaf. All batched arguments must have the same
    batch size ``B``. Other parameters as in :func:`simulate`, and

    shard : bool, optional
        Split the batch over all local devices (``shard_map``; results are
        the same as unsharded). Default (``None``): when there is more than
        one device, every batched axis is 0 and ``B`` is at least 2048 per
        device. On a CPU, XLA shows one device unless the process starts
        with ``XLA_FLAGS=--xla_force_host_platform_device_count=N``; the
        ``pendjax`` command sets N to the number of cores (see the README),
        which lets a rollout use them all.
    layout : {"auto", "vmap", "components"}
        How the batch is laid out. ``"vmap"``: ``jax.vmap`` of the single
        rollout, state (B, n). ``"components"``: the state as ``n`` arrays of
        shape (B,), faster on CPUs (struct of arrays; see
        ``docs/benchmarks.md``), possible when the plant and the controller
        are elementwise (:attr:`pendjax.plants.Plant.elementwise`), the
        controller is shared, continuous and stateless, and only the initial
        states, scalar plant parameters and disturbance parameters are
        batched (axis 0). ``"auto"`` (default) takes it when possible. The
        two give the same results (to rounding).

    Returns
    -------
    Trajectory
        ``ts`` (B, T+1), ``xs`` (B, T+1, n), ``us`` (B, T, m).
    """
    n_steps, disturbance, dtype = _prepare(plant, controller, x0, duration, n_steps, dt, disturbance, dtype)
    axes = (plant_axis, controller_axis, x0_axis, disturbance_axis)
    if all(a is None for a in axes):
        raise ValueError("simulate_batch: at least one of plant_axis, controller_axis, x0_axis, disturbance_axis must be set")
    x0 = jnp.asarray(x0)
    _check_inputs(
        _first_of_batch(plant, plant_axis, scalars_shared=True),
        _first_of_batch(controller, controller_axis),
        x0 if x0_axis is None else jnp.take(x0, 0, axis=x0_axis),
        dt, n_steps, method,
        _first_of_batch(disturbance, disturbance_axis, scalars_shared=True),
    )
    _check_save_every(save_every, n_steps)
    shards = _shards(shard, axes, plant, controller, x0, disturbance)
    layout = _layout(layout, axes, plant, controller, x0, disturbance)
    traj, finite = _batch_jit(
        plant, controller, x0, disturbance, t0, axes=axes, shards=shards, layout=layout, dtype=dtype, dt=float(dt),
        n_steps=int(n_steps),
        method=method, checkpoint=checkpoint, save_every=int(save_every), fast_trig=fastmath.fast_trig_enabled(),
    )
    _warn_if_not_finite(finite)
    return traj


#: Below this many rollouts per device, splitting the batch costs more than it gains.
_MIN_PER_DEVICE = 2048


def _shards(shard, axes, plant, controller, x0, disturbance) -> int:
    """How many local devices a batch is split over (1: not split)."""
    if shard is not None and not isinstance(shard, bool):
        raise ValueError(f"shard must be True, False or None (automatic), got {shard!r}")
    n = len(jax.local_devices())
    if shard is False or n == 1:
        return 1
    if any(a not in (None, 0) for a in axes):
        if shard:
            raise ValueError(f"shard=True needs every batched axis to be 0, got axes {axes}")
        return 1
    B = _batch_size(_batch_parts(plant, controller, x0, disturbance, axes))
    if shard is None and B < _MIN_PER_DEVICE * n:
        return 1
    return n


_LAYOUTS = ("auto", "vmap", "components")


def _layout(layout, axes, plant, controller, x0, disturbance) -> str:
    """``"components"`` where the batch can be laid out as state components, else ``"vmap"``."""
    if layout not in _LAYOUTS:
        raise ValueError(f"layout must be one of {_LAYOUTS}, got {layout!r}")
    if layout == "vmap":
        return "vmap"
    plant_axis, controller_axis, x0_axis, disturbance_axis = axes

    def scalar_fields_only(tree):
        return all(jnp.ndim(leaf) <= 1 for leaf in jax.tree.leaves(tree))

    reasons = []
    if x0_axis != 0 or jnp.ndim(x0) != 2:
        reasons.append("the initial states must be batched along axis 0")
    if controller_axis is not None:
        reasons.append("the controller must be shared")
    if plant_axis not in (None, 0) or not scalar_fields_only(plant):
        reasons.append("only scalar plant parameters may be batched, along axis 0")
    if disturbance_axis not in (None, 0) or not scalar_fields_only(disturbance):
        reasons.append("only scalar disturbance parameters may be batched, along axis 0")
    if not type(plant).elementwise:
        reasons.append(f"{type(plant).__name__} is not elementwise")
    if not controller.elementwise or controller.period is not None:
        reasons.append(f"{type(controller).__name__} is not a continuous elementwise law")
    elif jax.tree.leaves(controller.init(jnp.take(jnp.asarray(x0), 0, axis=0) if jnp.ndim(x0) == 2 else x0)):
        reasons.append(f"{type(controller).__name__} has internal state")
    if reasons:
        if layout == "components":
            raise ValueError("layout='components' is not possible here: " + "; ".join(reasons))
        return "vmap"
    return "components"


def _first_of_batch(tree, axis, scalars_shared=False):
    """One member of a batched pytree, for the boundary checks."""
    if axis is None:
        return tree

    def first(leaf):
        if scalars_shared and jnp.ndim(leaf) == 0:
            return leaf
        return jnp.take(jnp.asarray(leaf), 0, axis=axis)

    return jax.tree.map(first, tree)


def _check_save_every(save_every, n_steps):
    if not (isinstance(save_every, (int, np.integer)) and save_every >= 1 and n_steps % save_every == 0):
        raise ValueError(f"save_every must be a positive integer dividing n_steps = {n_steps}, got {save_every!r}")


def _batch_axes(plant, controller, x0, disturbance, axes):
    """vmap ``in_axes`` of the four batched arguments."""
    plant_axis, controller_axis, x0_axis, disturbance_axis = axes

    def scalar_leaves_shared(tree, axis):
        # Plant and disturbance parameters are scalars: a 0-d leaf is shared
        # by the batch, so one can batch just the masses, say.
        if axis is None:
            return None
        return jax.tree.map(lambda leaf: None if jnp.ndim(leaf) == 0 else axis, tree)

    return (scalar_leaves_shared(plant, plant_axis), controller_axis, x0_axis,
            scalar_leaves_shared(disturbance, disturbance_axis))


def _components_rollout(plant, controller, x0, disturbance, t0, *, dt, n_steps, method, checkpoint, save_every):
    """The batched scan in the component layout: the state is a tuple of ``n`` arrays of shape (B,).

    For an elementwise plant and a stateless, continuous, elementwise
    controller (see :attr:`pendjax.plants.Plant.elementwise`); the batch
    lives in each component, so every operation of the step runs on
    contiguous (B,) arrays. Same arithmetic as the vmapped rollout;
    returns the same :class:`Trajectory` shapes, batch first.
    """
    step = INTEGRATORS[method]
    n = x0.shape[-1]
    z = controller.init(x0[0])

    def advance(x, k):
        t = t0 + k * dt
        d = disturbance(t + 0.5 * dt)

        def f(tt, y):
            u = controller.output(tt, y, z)
            dx = plant.dynamics(y, u, d)
            return tuple(dx[i] for i in range(n)), u

        return step(f, t, x, dt)

    def chunk(x, j):
        x, u_first = advance(x, j * save_every)
        if save_every > 1:
            x, _ = jax.lax.scan(lambda c, k: (advance(c, k)[0], None), x, j * save_every + jnp.arange(1, save_every))
        return x, (jnp.stack(x, axis=-1), u_first)

    if checkpoint:
        chunk = jax.checkpoint(chunk)
    n_records = n_steps // save_every
    _, (xs, us) = jax.lax.scan(chunk, tuple(x0[:, i] for i in range(n)), jnp.arange(n_records))
    xs = jnp.concatenate([x0[None], xs], axis=0).swapaxes(0, 1)  # (B, T+1, n)
    us = jnp.moveaxis(us, -1, 0)  # (T, m, B) -> (B, T, m)
    ts = t0 + jnp.arange(n_records + 1, dtype=xs.dtype) * (dt * save_every)
    return Trajectory(ts=jnp.broadcast_to(ts, xs.shape[:2]), xs=xs, us=us)


def _vmapped(plant, controller, x0, disturbance, t0, *, axes, layout, dt, n_steps, method, checkpoint, save_every):
    if layout == "components":
        return _components_rollout(plant, controller, x0, disturbance, t0, dt=dt, n_steps=n_steps, method=method,
                                   checkpoint=checkpoint, save_every=save_every)

    def one(p, c, x, d):
        return _rollout(p, c, x, d, t0, dt=dt, n_steps=n_steps, method=method, checkpoint=checkpoint,
                        save_every=save_every)

    in_axes = _batch_axes(plant, controller, x0, disturbance, axes)
    return jax.vmap(one, in_axes=in_axes)(plant, controller, x0, disturbance)


def _batch_parts(plant, controller, x0, disturbance, axes):
    """Per argument: its leaves, tree structure, and which leaves carry the batch.

    Plant and disturbance parameters are scalars, so a 0-d leaf of a batched
    plant or disturbance is shared; every leaf of a batched controller or x0 is batched.
    """
    parts = []
    for tree, axis, scalars_shared in zip((plant, controller, x0, disturbance), axes, (True, False, False, True)):
        leaves, treedef = jax.tree.flatten(tree)
        flags = [axis is not None and not (scalars_shared and jnp.ndim(leaf) == 0) for leaf in leaves]
        parts.append((leaves, treedef, flags))
    return parts


def _batch_size(parts) -> int:
    return next(int(jnp.shape(leaf)[0]) for leaves, _, flags in parts for leaf, f in zip(leaves, flags) if f)


def _batch(plant, controller, x0, disturbance, t0, *, axes, shards, **kw):
    """vmap over the batch, split over ``shards`` local devices with ``shard_map`` when > 1.

    Each device runs the vmapped rollout on its slice (batched axes must be
    0); the batch is padded by repeating its last member to a multiple of
    ``shards``, and the padding dropped. ``check_vma=False``: with the check
    on, JAX puts an all-reduce into every step of the backward scan. The
    cotangents of shared arguments are summed over the shards by
    shard_map's transpose.
    """
    if shards == 1:
        return _vmapped(plant, controller, x0, disturbance, t0, axes=axes, **kw)
    from jax.sharding import Mesh, PartitionSpec

    parts = _batch_parts(plant, controller, x0, disturbance, axes)
    B = _batch_size(parts)
    padded = -(-B // shards) * shards

    def pad(leaf):
        if padded == B:
            return leaf
        tail = jnp.repeat(jnp.asarray(leaf)[-1:], padded - B, axis=0)
        return jnp.concatenate([jnp.asarray(leaf), tail], axis=0)

    args, specs = [], []
    for leaves, treedef, flags in parts:
        args.append(treedef.unflatten([pad(leaf) if f else leaf for leaf, f in zip(leaves, flags)]))
        specs.append(treedef.unflatten([PartitionSpec("batch") if f else PartitionSpec() for f in flags]))
    mesh = Mesh(np.array(jax.local_devices()[:shards]), ("batch",))
    body = jax.shard_map(lambda p, c, x, d, t: _vmapped(p, c, x, d, t, axes=axes, **kw), mesh=mesh,
                         in_specs=tuple(specs) + (PartitionSpec(),), out_specs=PartitionSpec("batch"),
                         check_vma=False)
    traj = body(*args, t0)
    return jax.tree.map(lambda a: a[:B], traj) if padded != B else traj


_batch_jit = jax.jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: _cast_and_run(
        _batch, dtype, (plant, controller, x0, disturbance, t0), **kw),
    static_argnames=("axes", "shards", "layout") + _STATIC,
)
