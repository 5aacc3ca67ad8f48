"""How a batch is laid out on the hardware: struct-of-arrays state components, and sharding over devices.

Two choices measured on a 2-core CPU (``docs/benchmarks.md``):

* the **component layout** keeps each state component as one contiguous
  (B,) array instead of vmap's (B, n), which XLA vectorises better;
* **sharding** splits the batch over the local devices with ``shard_map``
  (on a CPU, XLA shows one device per process unless told otherwise).

Both give the same results as the plain vmapped rollout, to rounding.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.tree_util import PyTreeDef

from .._pytree import is_dynamic
from .integrators import as_integrator
from .rollout import poison_if_invalid, recorded_scan
from .trajectory import Trajectory

__all__ = ["LAYOUTS", "MIN_PER_DEVICE", "choose_layout", "choose_shards", "components_rollout", "sharded"]

LAYOUTS = ("auto", "vmap", "components")
#: Below this many rollouts per device, splitting the batch costs more than it gains. Measured on a 2-core
#: CPU (docs/benchmarks.md): from 256 per device the split wins for smooth rollouts, trajectories and
#: gradients, and ties with the bare hard-clip forward pass at 512 (an earlier figure of 2048 per device
#: came from that bare pass alone). Other backends run one device per chip, so the threshold rarely applies.
MIN_PER_DEVICE = 256


def _ndim(leaf):
    return np.ndim(leaf) if is_dynamic(leaf) else 0


def choose_layout(
    layout: str,
    axes: Sequence[int | None],
    plant: Any,
    controller: Any,
    x0: jax.Array,
    disturbance: Any,
    plant_elementwise: bool,
) -> str:
    """``"components"`` where the batch can be laid out as state components, else ``"vmap"``."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    if layout == "vmap":
        return "vmap"
    plant_axis, controller_axis, x0_axis, disturbance_axis = axes

    def scalar_fields_only(tree):
        return all(_ndim(leaf) <= 1 for leaf in jax.tree.leaves(tree))

    reasons = []
    if x0_axis != 0 or np.ndim(x0) != 2:
        reasons.append("the initial states must be batched along axis 0")
    if controller_axis is not None:
        reasons.append("the controller must be shared")
    if plant_axis not in (None, 0) or not scalar_fields_only(plant):
        reasons.append("only scalar plant parameters may be batched, along axis 0")
    if disturbance_axis not in (None, 0) or not scalar_fields_only(disturbance):
        reasons.append("only scalar disturbance parameters may be batched, along axis 0")
    if not plant_elementwise:
        reasons.append(f"{type(plant).__name__} is not elementwise")
    if not controller.elementwise or controller.period is not None:
        reasons.append(f"{type(controller).__name__} is not a continuous elementwise law")
    elif jax.tree.leaves(controller.init(jnp.take(jnp.asarray(x0), 0, axis=0) if np.ndim(x0) == 2 else x0)):
        reasons.append(f"{type(controller).__name__} has internal state")
    if reasons:
        if layout == "components":
            raise ValueError("layout='components' is not possible here: " + "; ".join(reasons))
        return "vmap"
    return "components"


def choose_shards(shard: bool | None, axes: Sequence[int | None], batch_size: int) -> int:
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
    if shard is None and batch_size < MIN_PER_DEVICE * n:
        return 1
    return n


def components_rollout(
    plant: Any,
    controller: Any,
    x0: jax.Array,
    disturbance: Any,
    t0: float | jax.Array,
    *,
    dt: float,
    n_steps: int,
    method: str,
    checkpoint: bool,
    save_every: int,
) -> Trajectory:
    """The batched scan in the component layout: the state is a tuple of ``n`` arrays of shape (B,).

    For an elementwise plant and a stateless, continuous, elementwise
    controller (see :attr:`pendjax.plants.Plant.elementwise`); the batch
    lives in each component, so every operation of the step runs on
    contiguous (B,) arrays. Same arithmetic as the vmapped rollout;
    returns the same :class:`Trajectory` shapes, batch first.
    """
    step = as_integrator(method).step
    n = x0.shape[-1]
    x0 = poison_if_invalid(x0, plant, controller, disturbance, batch=x0.shape[0])
    z = controller.init(x0[0])

    def advance(x, k):
        t = t0 + k * dt
        d = disturbance(t + 0.5 * dt)

        def f(tt, y):
            u = controller.output(tt, y, z)
            dx = plant.dynamics(y, u, d)
            return tuple(dx[i] for i in range(n)), u

        return step(f, t, x, dt)

    n_records = n_steps // save_every
    xs, us = recorded_scan(
        advance, tuple(x0[:, i] for i in range(n)), n_steps, save_every, checkpoint, lambda x: jnp.stack(x, axis=-1)
    )
    xs = jnp.concatenate([x0[None], xs], axis=0).swapaxes(0, 1)  # (B, T+1, n)
    us = jnp.moveaxis(us, -1, 0)  # (T, m, B) -> (B, T, m)
    ts = t0 + jnp.arange(n_records + 1, dtype=xs.dtype) * (dt * save_every)
    return Trajectory(ts=jnp.broadcast_to(ts, xs.shape[:2]), xs=xs, us=us)


def sharded(
    run: Callable[..., Any],
    parts: Sequence[tuple[list[Any], PyTreeDef, list[bool]]],
    batch_size: int,
    shards: int,
    t0: float | jax.Array,
) -> Any:
    """``run(*args, t0)`` with the batch split over ``shards`` local devices by ``shard_map``.

    ``parts`` is, per argument, ``(leaves, treedef, batched_flags)``; the
    batched leaves (axis 0) are padded by repeating the last member to a
    multiple of ``shards``, and the padding dropped from the result. Only
    array leaves cross the ``shard_map`` boundary; the others are closed over
    (filter semantics). ``check_vma=False``: with the check on, JAX puts an
    all-reduce into every step of the backward scan. The cotangents of
    shared arguments are summed over the shards by shard_map's transpose.
    """
    from jax.sharding import Mesh, PartitionSpec

    B = batch_size
    padded = -(-B // shards) * shards

    def pad(leaf):
        if padded == B:
            return leaf
        tail = jnp.repeat(jnp.asarray(leaf)[-1:], padded - B, axis=0)
        return jnp.concatenate([jnp.asarray(leaf), tail], axis=0)

    dynamic, specs, rebuild = [], [], []
    for leaves, treedef, flags in parts:
        idx = [i for i, leaf in enumerate(leaves) if is_dynamic(leaf)]
        dynamic.append([pad(leaves[i]) if flags[i] else leaves[i] for i in idx])
        specs.append([PartitionSpec("batch") if flags[i] else PartitionSpec() for i in idx])
        rebuild.append((leaves, treedef, idx))

    def body(dyn, t):
        args = []
        for d, (leaves, treedef, idx) in zip(dyn, rebuild):
            full = list(leaves)
            for i, v in zip(idx, d):
                full[i] = v
            args.append(treedef.unflatten(full))
        return run(*args, t)

    mesh = Mesh(np.array(jax.local_devices()[:shards]), ("batch",))
    traj = jax.shard_map(
        body, mesh=mesh, in_specs=(specs, PartitionSpec()), out_specs=PartitionSpec("batch"), check_vma=False
    )(dynamic, t0)
    return jax.tree.map(lambda a: a[:B], traj) if padded != B else traj
