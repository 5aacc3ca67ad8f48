"""Batches of closed loops: which arguments carry the batch, and :func:`simulate_batch`.

Each of plant, controller, initial state and disturbance is either shared
(axis ``None``) or batched along an axis, as for ``jax.vmap``'s
``in_axes``. Plant and disturbance parameters are scalars, so a 0-d leaf of
a batched plant or disturbance is shared by the whole batch (batch just the
masses with ``plant.replace(m=masses)``); every array leaf of a batched
controller or x0 is batched. Non-array leaves (functions, strings) are
static and never batched.
"""

from __future__ import annotations

from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .. import fastmath
from .._pytree import filter_jit, is_dynamic, tracing
from ..plants.base import describe
from .checks import check_save_every, check_single, resolve
from .layout import choose_layout, choose_shards, components_rollout, sharded
from .rollout import STATIC, cast_and_run, rollout, warn_if_not_finite
from .trajectory import Trajectory

__all__ = ["simulate_batch", "batch_parts", "batch_size"]

_NAMES = ("plant", "controller", "x0", "disturbance")
#: Per argument: is a 0-d leaf shared by the batch (plant and disturbance parameters are scalars)?
_SCALARS_SHARED = (True, False, False, True)


def batch_parts(args, axes):
    """Per argument: its leaves, tree structure, and which leaves carry the batch."""
    parts = []
    for tree, axis, scalars_shared in zip(args, axes, _SCALARS_SHARED):
        leaves, treedef = jax.tree.flatten(tree)
        flags = [axis is not None and is_dynamic(leaf) and not (scalars_shared and np.ndim(leaf) == 0)
                 for leaf in leaves]
        parts.append((leaves, treedef, flags))
    return parts


def batch_size(parts, axes) -> int:
    """The common batch size ``B`` of the batched leaves; a clear error if they disagree."""
    sizes = {}
    for name, axis, (leaves, _, flags) in zip(_NAMES, axes, parts):
        for leaf, f in zip(leaves, flags):
            if f:
                shape = np.shape(leaf)
                if len(shape) <= axis:
                    raise ValueError(f"{name} is batched along axis {axis} but has a leaf of shape {shape}")
                sizes.setdefault(int(shape[axis]), name)
    if not sizes:
        raise ValueError("simulate_batch: no batched leaf: the batched arguments hold no arrays to batch over")
    if len(sizes) > 1:
        raise ValueError("the batched arguments must share one batch size, got "
                         + ", ".join(f"{b} ({name})" for b, name in sorted(sizes.items())))
    return next(iter(sizes))


def _first_member(tree, axis, scalars_shared):
    """One member of a batched pytree, for the boundary checks."""
    if axis is None:
        return tree

    def first(leaf):
        if not is_dynamic(leaf) or (scalars_shared and np.ndim(leaf) == 0):
            return leaf
        return jnp.take(jnp.asarray(leaf), 0, axis=axis)

    return jax.tree.map(first, tree)


def _in_axes(args, axes):
    """vmap ``in_axes`` of the four arguments, leaf by leaf."""
    out = []
    for tree, axis, scalars_shared in zip(args, axes, _SCALARS_SHARED):
        if axis is None:
            out.append(None)
        else:
            out.append(jax.tree.map(
                lambda leaf: axis if is_dynamic(leaf) and not (scalars_shared and np.ndim(leaf) == 0) else None, tree))
    return tuple(out)


def _vmapped(plant, controller, x0, disturbance, t0, *, axes, layout, dt, n_steps, method, checkpoint, save_every):
    if layout == "components":
        return components_rollout(plant, controller, x0, disturbance, t0, dt=dt, n_steps=n_steps, method=method,
                                  checkpoint=checkpoint, save_every=save_every)

    def one(p, c, x, d):
        return rollout(p, c, x, d, t0, dt=dt, n_steps=n_steps, method=method, checkpoint=checkpoint,
                       save_every=save_every)

    args = (plant, controller, x0, disturbance)
    return jax.vmap(one, in_axes=_in_axes(args, axes))(*args)


def _batch(plant, controller, x0, disturbance, t0, *, axes, shards, **kw):
    """vmap over the batch, split over ``shards`` local devices when > 1 (see :func:`~pendjax.sim.layout.sharded`)."""
    if shards == 1:
        return _vmapped(plant, controller, x0, disturbance, t0, axes=axes, **kw)
    args = (plant, controller, x0, disturbance)
    parts = batch_parts(args, axes)
    return sharded(lambda p, c, x, d, t: _vmapped(p, c, x, d, t, axes=axes, **kw), parts,
                   batch_size(parts, axes), shards, t0)


_batch_jit = filter_jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: cast_and_run(
        _batch, dtype, (plant, controller, x0, disturbance, t0), **kw),
    static_argnames=("axes", "shards", "layout") + STATIC,
)


def simulate_batch(
    plant,
    controller,
    x0,
    *,
    plant_axis: Optional[int] = None,
    controller_axis: Optional[int] = None,
    x0_axis: Optional[int] = 0,
    disturbance=None,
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
    must be batched in every array leaf. All batched arguments must have the
    same batch size ``B``. Other parameters as in :func:`simulate`, and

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

    Raises
    ------
    ValueError
        As :func:`simulate`, for the batch's first member, and for batched
        arguments of different batch sizes. Every member of a batched plant
        is validated (its parameters are checked as arrays).
    """
    controller, n_steps, dt, disturbance, dtype = resolve(controller, x0, duration, n_steps, dt, disturbance, dtype)
    axes = (plant_axis, controller_axis, x0_axis, disturbance_axis)
    for name, a in zip(_NAMES, axes):
        if a is not None and (isinstance(a, bool) or not isinstance(a, int) or a < 0):
            raise ValueError(f"{name}_axis must be None or a non-negative integer, got {a!r}")
    if all(a is None for a in axes):
        raise ValueError("simulate_batch: at least one of plant_axis, controller_axis, x0_axis, disturbance_axis "
                         "must be set")
    x0 = jnp.asarray(x0)
    args = (plant, controller, x0, disturbance)
    parts = batch_parts(args, axes)
    B = batch_size(parts, axes)
    if plant_axis is not None and callable(getattr(plant, "check", None)) and not tracing():
        plant.check()  # parameters are checked as arrays: every member of the batch
    check_single(_first_member(plant, plant_axis, True), _first_member(controller, controller_axis, False),
                 x0 if x0_axis is None else jnp.take(x0, 0, axis=x0_axis), dt, n_steps, method,
                 _first_member(disturbance, disturbance_axis, True), plant_check=plant_axis is None)
    check_save_every(save_every, n_steps)
    shards = choose_shards(shard, axes, B)
    layout = choose_layout(layout, axes, plant, controller, x0, disturbance, describe(plant).elementwise)
    traj, finite = _batch_jit(
        plant, controller, x0, disturbance, t0, axes=axes, shards=shards, layout=layout, dtype=dtype, dt=dt,
        n_steps=n_steps, method=method, checkpoint=bool(checkpoint), save_every=int(save_every),
        fast_math=fastmath.switches(),
    )
    warn_if_not_finite(finite)
    return traj
