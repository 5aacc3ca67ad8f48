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

from collections.abc import Callable, Collection, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import numpy.typing as npt
from jax.tree_util import PyTreeDef

from .. import fastmath
from .._pytree import filter_jit, is_dynamic, is_traced, tracing
from ..plants.base import describe
from .checks import (
    as_state,
    check_batched_finite,
    check_batched_states,
    check_flag,
    check_members,
    check_memory,
    check_save_every,
    check_single,
    check_t0,
    resolve,
)
from .integrators import Integrator, as_integrator
from .layout import choose_layout, choose_shards, components_rollout, sharded
from .rollout import STATIC, cast_and_run, rollout, run_guarded
from .trajectory import Trajectory

__all__ = ["simulate_batch", "batch_parts", "batch_size", "check_axes", "check_batch"]

_NAMES = ("plant", "controller", "x0", "disturbance")
#: Per argument: is a 0-d leaf shared by the batch (plant and disturbance parameters are scalars)?
_SCALARS_SHARED = (True, False, False, True)


def batch_parts(args: Sequence[Any], axes: Sequence[int | None]) -> list[tuple[list[Any], PyTreeDef, list[bool]]]:
    """Per argument: its leaves, tree structure, and which leaves carry the batch."""
    parts = []
    for tree, axis, scalars_shared in zip(args, axes, _SCALARS_SHARED):
        leaves, treedef = jax.tree.flatten(tree)
        flags = [
            axis is not None and is_dynamic(leaf) and not (scalars_shared and np.ndim(leaf) == 0) for leaf in leaves
        ]
        parts.append((leaves, treedef, flags))
    return parts


def batch_size(parts: Sequence[tuple[list[Any], PyTreeDef, list[bool]]], axes: Sequence[int | None]) -> int:
    """The common batch size ``B`` of the batched leaves; a clear error, naming the leaf, if they disagree."""
    sizes: dict[int, str] = {}
    short: list = []
    for name, axis, (leaves, treedef, flags) in zip(_NAMES, axes, parts):
        for i, (leaf, f) in enumerate(zip(leaves, flags)):
            if f:
                shape = np.shape(leaf)
                if len(shape) <= axis:  # type: ignore[operator]  # a batched leaf (f) has an axis
                    short.append((name, axis, treedef, leaves, i, shape))
                else:
                    sizes.setdefault(int(shape[axis]), _leaf_name(name, treedef, leaves, i))
    if short:
        name, axis, treedef, leaves, i, shape = short[0]
        expected = (
            f"; expected an axis {axis} of length {next(iter(sizes))} (the batch size, from "
            f"{next(iter(sizes.values()))})"
            if len(sizes) == 1
            else ""
        )
        raise ValueError(
            f"{name} is batched along axis {axis} but its leaf {_leaf_name(name, treedef, leaves, i)} "
            f"has shape {shape}{expected}; give every array leaf of a batched {name} the batch axis, "
            f"or pass {name}_axis=None to share it"
        )
    if not sizes:
        raise ValueError(
            "simulate_batch: no batched leaf: the batched arguments hold no arrays to batch over"
            + _opaque_hint(parts, axes)
        )
    if len(sizes) > 1:
        raise ValueError(
            "the batched arguments must share one batch size, got "
            + ", ".join(f"{b} ({leaf})" for b, leaf in sorted(sizes.items()))
        )
    return next(iter(sizes))


def _leaf_name(name, treedef, leaves, i) -> str:
    """Leaf ``i`` of an argument by its pytree path, e.g. ``controller.K`` (only on the error path: it rebuilds the
    tree)."""
    try:
        paths = [p for p, _ in jax.tree_util.tree_flatten_with_path(treedef.unflatten(leaves))[0]]
        return name + jax.tree_util.keystr(paths[i])
    except Exception:  # a node type that cannot be rebuilt from these leaves: its position still tells which
        return f"{name} (leaf {i})"


def _opaque_hint(parts, axes) -> str:
    """Why a batched argument has nothing to batch: a class that is not a pytree is one opaque leaf."""
    for name, axis, (leaves, treedef, _) in zip(_NAMES, axes, parts):
        if axis is not None and treedef.num_leaves == 1 and treedef.num_nodes == 1 and not is_dynamic(leaves[0]):
            cls = type(leaves[0])
            return (
                f": {name} ({cls.__module__}.{cls.__qualname__}) is not a registered JAX pytree, so JAX sees "
                f"one opaque object, not its parameters. Make the class a pytree (the class decorator "
                f"@pendjax.plant_dataclass, or jax.tree_util.register_dataclass) to batch over {name}s, "
                f"or pass {name}_axis=None"
            )
    for name, axis, (leaves, _, _) in zip(_NAMES, axes, parts):
        if axis is not None and _SCALARS_SHARED[_NAMES.index(name)] and any(is_dynamic(leaf) for leaf in leaves):
            return (
                f": every numeric leaf of {name} is a scalar, shared by the batch (batch a parameter by giving "
                f"it an array, e.g. {name}.replace(m=masses))"
            )
    return ""


def check_axes(axes: Sequence[int | None], allowed: Collection[int | None] | None = None) -> tuple[int | None, ...]:
    """The four batch axes as ints or None; a clear error naming the one that is neither (``allowed``: a set of
    permitted values, e.g. ``{None, 0}``)."""
    out = []
    for name, a in zip(_NAMES, axes):
        if a is not None:
            if isinstance(a, (bool, np.bool_)) or not isinstance(a, (int, np.integer)) or a < 0:
                raise ValueError(f"{name}_axis must be None or a non-negative integer, got {a!r}")
            a = int(a)
        if allowed is not None and a not in allowed:
            raise ValueError(f"{name}_axis must be one of {sorted(allowed, key=str)}, got {a!r}")
        out.append(a)
    if all(a is None for a in out):
        raise ValueError(
            "at least one of plant_axis, controller_axis, x0_axis, disturbance_axis must be set "
            "(which arguments carry the batch)"
        )
    return tuple(out)


def check_batch(
    plant: Any, controller: Any, x0: jax.Array, disturbance: Any, axes: Sequence[int | None]
) -> tuple[list[tuple[list[Any], PyTreeDef, list[bool]]], int]:
    """Batch size and every member's values, before any rollout: ``(parts, B)`` (see :func:`batch_parts`).

    Every member of a batched plant, controller and disturbance has its
    constrained parameters checked, every member of a batched controller
    its gains (floating leaves) and every batched initial state its
    finiteness, by vectorised numpy on concrete values (skipped on tracers);
    an error names the argument and the first offending member.
    """
    parts = batch_parts((plant, controller, x0, disturbance), axes)
    B = batch_size(parts, axes)
    if not tracing():
        for name, tree, axis in (
            ("plant", plant, axes[0]),
            ("controller", controller, axes[1]),
            ("disturbance", disturbance, axes[3]),
        ):
            check_members(tree, axis, name)
        check_batched_finite(controller, axes[1], "controller")
        check_batched_states(x0, axes[2])
    return parts, B


def _first_member(tree, axis, scalars_shared):
    """One member of a batched pytree, for the boundary checks."""
    if axis is None:
        return tree

    def first(leaf):
        if not is_dynamic(leaf) or (scalars_shared and np.ndim(leaf) == 0):
            return leaf
        return jnp.take(jnp.asarray(leaf), 0, axis=axis)

    return jax.tree.map(first, tree)


def _first_state(x0, axis):
    """The first member's initial state, for the boundary checks: taken in numpy where ``x0`` is concrete
    (``jnp.take`` compiled a program of its own on a first call, 0.1 s)."""
    if axis is None:
        return x0
    if is_traced(x0):
        return jnp.take(x0, 0, axis=axis)
    return np.take(np.asarray(x0), 0, axis=axis)


def _in_axes(args, axes):
    """vmap ``in_axes`` of the four arguments, leaf by leaf."""
    out = []
    for tree, axis, scalars_shared in zip(args, axes, _SCALARS_SHARED):
        if axis is None:
            out.append(None)
        else:
            out.append(
                jax.tree.map(
                    lambda leaf: axis if is_dynamic(leaf) and not (scalars_shared and np.ndim(leaf) == 0) else None,
                    tree,
                )
            )
    return tuple(out)


def _vmapped(plant, controller, x0, disturbance, t0, *, axes, layout, dt, n_steps, method, checkpoint, save_every):
    if layout == "components":
        return components_rollout(
            plant,
            controller,
            x0,
            disturbance,
            t0,
            dt=dt,
            n_steps=n_steps,
            method=method,
            checkpoint=checkpoint,
            save_every=save_every,
        )

    def one(p, c, x, d):
        return rollout(
            p, c, x, d, t0, dt=dt, n_steps=n_steps, method=method, checkpoint=checkpoint, save_every=save_every
        )

    args = (plant, controller, x0, disturbance)
    return jax.vmap(one, in_axes=_in_axes(args, axes))(*args)


def _batch(plant, controller, x0, disturbance, t0, *, axes, shards, **kw):
    """vmap over the batch, split over ``shards`` local devices when > 1 (see :func:`~pendjax.sim.layout.sharded`)."""
    if shards == 1:
        return _vmapped(plant, controller, x0, disturbance, t0, axes=axes, **kw)
    args = (plant, controller, x0, disturbance)
    parts = batch_parts(args, axes)
    return sharded(
        lambda p, c, x, d, t: _vmapped(p, c, x, d, t, axes=axes, **kw), parts, batch_size(parts, axes), shards, t0
    )


_batch_jit = filter_jit(
    lambda plant, controller, x0, disturbance, t0, *, dtype, **kw: cast_and_run(
        _batch, dtype, (plant, controller, x0, disturbance, t0), **kw
    ),
    static_argnames=("axes", "shards", "layout") + STATIC,
)


def simulate_batch(
    plant: Any,
    controller: Any,
    x0: npt.ArrayLike,
    *,
    plant_axis: int | None = None,
    controller_axis: int | None = None,
    x0_axis: int | None = 0,
    disturbance: Callable[[Any], Any] | None = None,
    disturbance_axis: int | None = None,
    duration: float | None = None,
    n_steps: int | None = None,
    dt: float = 1e-3,
    t0: float = 0.0,
    method: Integrator | str = "rk4",
    checkpoint: bool = False,
    save_every: int = 1,
    dtype: Any = None,
    shard: bool | None = None,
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
        As :func:`simulate` (the structure checks on the batch's first
        member), for batched arguments of different batch sizes, and for any
        member of the batch whose parameters are out of range or whose initial
        state is not finite: every member is checked, by vectorised numpy, and
        the error names the argument and the first offending member.
    TrajectoryTooLarge
        When the batch's recorded trajectories would not fit in memory.
    """
    controller, n_steps, dt, disturbance, dtype = resolve(controller, x0, duration, n_steps, dt, disturbance, dtype)
    axes = check_axes((plant_axis, controller_axis, x0_axis, disturbance_axis))
    plant_axis, controller_axis, x0_axis, disturbance_axis = axes
    x0 = jnp.asarray(as_state(x0))
    if not jnp.issubdtype(x0.dtype, jnp.floating):
        x0 = x0.astype(dtype)
    check_t0(t0)
    parts, B = check_batch(plant, controller, x0, disturbance, axes)
    if plant_axis is not None and callable(getattr(plant, "check", None)) and not tracing():
        plant.check()  # a user's own checks, on the parameters as arrays: every member of the batch
    integrator = as_integrator(method)
    info = check_single(
        _first_member(plant, plant_axis, True),
        _first_member(controller, controller_axis, False),
        _first_state(x0, x0_axis),
        dt,
        n_steps,
        integrator,
        _first_member(disturbance, disturbance_axis, True),
        plant_check=plant_axis is None,
    )
    save_every = check_save_every(save_every, n_steps)
    checkpoint = check_flag(checkpoint, "checkpoint")
    check_memory("simulate_batch", n_steps, save_every, info.state_dim, info.input_dim, dtype, batch=B)
    shards = choose_shards(shard, axes, B)
    layout = choose_layout(layout, axes, plant, controller, x0, disturbance, describe(plant).elementwise)
    return run_guarded(
        "simulate_batch",
        _batch_jit,
        plant,
        controller,
        x0,
        disturbance,
        t0,
        axes=axes,
        shards=shards,
        layout=layout,
        dtype=dtype,
        dt=dt,
        n_steps=n_steps,
        method=integrator,
        checkpoint=checkpoint,
        save_every=save_every,
        fast_math=fastmath.switches(),
    )
