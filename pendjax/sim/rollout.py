"""Closed-loop rollouts with ``lax.scan``: continuous or sampled control, disturbances, batches."""

from __future__ import annotations

import math
import warnings
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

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


def _check_controller_fits(plant, controller, x0):
    """Trace the controller once on the plant's state shape: a mismatch is a clear error here, not deep in a scan."""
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


def _cast_and_run(run, dtype, args, **kw):
    """Cast to the rollout dtype inside the trace (free there, a dispatch per leaf outside) and flag non-finite results."""
    traj = run(*_cast(args, dtype), **kw)
    return traj, jnp.all(traj.is_finite())


_STATIC = ("dtype", "dt", "n_steps", "method", "checkpoint", "save_every")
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
        checkpoint=checkpoint, save_every=int(save_every),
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
) -> Trajectory:
    """Simulate a batch of closed loops in one vectorised call (``vmap``).

    Each of ``plant``, ``controller``, ``x0`` and ``disturbance`` is either
    shared (axis ``None``) or batched along the given axis, as for
    ``jax.vmap``'s ``in_axes``; build batched pytrees with
    :func:`pendjax.stack`. For the plant and the disturbance, whose
    parameters are scalars, a 0-d field is shared by the whole batch, so
    ``plant.replace(m=masses)`` batches the mass alone; a batched controller
    must be batched in every leaf. All batched arguments must have the same
    batch size ``B``. Other parameters as in :func:`simulate`.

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
    traj, finite = _batch_jit(
        plant, controller, x0, disturbance, t0, axes=axes, dtype=dtype, dt=float(dt), n_steps=int(n_steps),
        method=method, checkpoint=checkpoint, save_every=int(save_every),
    )
    _warn_if_not_finite(finite)
    return traj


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


def _batch(plant, controller, x0, disturbance, t0, *, axes, dt, n_steps, method, checkpoint, save_every):
    def one(p, c, x, d):
        return _rollout(p, c, x, d, t0, dt=dt, n_steps=n_steps, method=method, checkpoint=checkpoint,
                        save_every=save_every)

    plant_axis, controller_axis, x0_axis, disturbance_axis = axes

    def scalar_leaves_shared(tree, axis):
        # Plant and disturbance parameters are scalars: a 0-d leaf is shared
        # by the batch, so one can batch just the masses, say.
        if axis is None:
            return None
        return jax.tree.map(lambda leaf: None if jnp.ndim(leaf) == 0 else axis, tree)

    in_axes = (scalar_leaves_shared(plant, plant_axis), controller_axis, x0_axis,
               scalar_leaves_shared(disturbance, disturbance_axis))
    return jax.vmap(one, in_axes=in_axes)(plant, controller, x0, disturbance)


_batch_jit = jax.jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: _cast_and_run(
        _batch, dtype, (plant, controller, x0, disturbance, t0), **kw),
    static_argnames=("axes",) + _STATIC,
)
