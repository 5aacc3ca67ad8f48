"""Several processes, one computation: pendjax on ``jax.distributed``.

Call :func:`initialize` once per process, before anything else touches JAX
(``pendjax robust --distributed`` and ``pendjax tune --distributed`` do it).
From then on the batch of a robustness evaluation is cut into one
contiguous span per process (:func:`process_span`), each process runs its
span on its own devices, and the results are gathered in process order
(:func:`gather`), so every process holds what a one-process run returns.
Tuning lays the training batch over the global mesh instead
(:func:`constrain_batch` inside the jitted step): XLA's SPMD partitioner
splits the rollouts over every device of every process and all-reduces the
gradient, whatever the objective's aggregation.

With one process every helper here is the identity (or a constant), and
nothing in pendjax calls into the distributed runtime: no flag, no new
dependency, the same programs. Launching on SLURM or by hand:
``docs/distributed.md``.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import numpy as np

__all__ = [
    "ProcessInfo",
    "initialize",
    "is_distributed",
    "is_primary",
    "process_span",
    "gather",
    "any_process",
    "constrain_batch",
]


class ProcessInfo(NamedTuple):
    """Where this process stands: its index, the number of processes, and its and all devices."""

    process_id: int
    process_count: int
    local_device_count: int
    device_count: int


def _info() -> ProcessInfo:
    return ProcessInfo(jax.process_index(), jax.process_count(), jax.local_device_count(), jax.device_count())


def _check_address(address):
    if not isinstance(address, str):
        raise ValueError(
            f"coordinator_address must be a string 'HOST:PORT' (e.g. '10.0.0.1:1234'), got "
            f"{type(address).__name__} {address!r}"
        )
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(
            f"coordinator_address must be 'HOST:PORT' with a port in 1..65535 (e.g. '10.0.0.1:1234'), got {address!r}"
        )


def _check_count(value, name, low):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def initialize(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    local_device_ids: int | Sequence[int] | None = None,
    timeout_s: int = 300,
) -> ProcessInfo:
    """Join this process to a multi-process JAX run (``jax.distributed.initialize``); idempotent.

    Call it first, before any JAX computation in the process. Arguments
    left ``None`` are found by JAX itself: ``JAX_COORDINATOR_ADDRESS``, and
    on SLURM (``srun``) or Open MPI (``mpirun``) the whole layout. On a CPU
    host the cross-process collectives need an implementation (gloo); it is
    set here unless one is already chosen. A second call in an initialized
    process returns the same :class:`ProcessInfo` and does nothing else.

    Parameters
    ----------
    coordinator_address : str, optional
        ``"HOST:PORT"`` of process 0, reachable from every process.
    num_processes : int, optional
        Number of processes (>= 1).
    process_id : int, optional
        This process's index, ``0 <= process_id < num_processes``.
    local_device_ids : int or sequence of int, optional
        Which of the host's accelerators this process uses (default: JAX's choice).
    timeout_s : int
        How long to wait for every process to join, s.

    Returns
    -------
    ProcessInfo

    Raises
    ------
    ValueError
        A malformed argument (named), no layout found in the arguments or
        the environment, or JAX already started in this process.
    """
    if jax.distributed.is_initialized():
        return _info()
    if coordinator_address is not None:
        _check_address(coordinator_address)
    if num_processes is not None:
        num_processes = _check_count(num_processes, "num_processes", 1)
    if process_id is not None:
        process_id = _check_count(process_id, "process_id", 0)
        if num_processes is not None and process_id >= num_processes:
            raise ValueError(f"process_id must be below num_processes ({num_processes}), got {process_id}")
    timeout_s = _check_count(timeout_s, "timeout_s", 1)
    try:  # JAX has no public "have the backends started?"; without the private one, JAX's own error stands
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
    except (ImportError, AttributeError):
        started = False
    if started:
        raise ValueError(
            "initialize must be called before any JAX computation in this process (JAX has already "
            "started its devices); call pendjax.distributed.initialize() first"
        )
    # The CPU client's cross-process collectives (the all-gather of results, the all-reduce of gradients)
    # need an implementation; gloo ships with jaxlib. Older JAX defaults to none, so set it unless chosen.
    if jax.config.jax_cpu_collectives_implementation in (None, "", "none"):  # type: ignore[attr-defined]
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address,
            num_processes,
            process_id,
            local_device_ids=local_device_ids,
            initialization_timeout=timeout_s,
        )
    except ValueError as e:
        if "should be defined" in str(e) or "must be defined" in str(e):
            raise ValueError(
                "initialize: no cluster found in the environment (SLURM, Open MPI) and not all of "
                "coordinator_address, num_processes and process_id given "
                f"(got {coordinator_address!r}, {num_processes!r}, {process_id!r}): give all three, "
                "e.g. initialize('10.0.0.1:1234', 2, 0) on process 0"
            ) from None
        raise
    return _info()


def is_distributed() -> bool:
    """More than one process in this run."""
    return jax.process_count() > 1


def is_primary() -> bool:
    """This is process 0: the one that writes files and shows progress."""
    return jax.process_index() == 0


def process_span(batch: int, process_id: int | None = None, process_count: int | None = None) -> tuple:
    """The contiguous rows ``[lo, hi)`` of a batch of ``batch`` that process ``process_id`` computes.

    Balanced: the spans differ in length by at most one, the longer ones
    first, and in process order they cover ``0 .. batch`` exactly (a span is
    empty when there are more processes than rows). Defaults: this process
    of this run.
    """
    batch = _check_count(batch, "batch", 0)
    count = jax.process_count() if process_count is None else _check_count(process_count, "process_count", 1)
    i = jax.process_index() if process_id is None else _check_count(process_id, "process_id", 0)
    if i >= count:
        raise ValueError(f"process_id must be below process_count ({count}), got {i}")
    base, extra = divmod(batch, count)
    lo = i * base + min(i, extra)
    return lo, lo + base + (1 if i < extra else 0)


def gather(tree: Any, batch: int) -> Any:
    """Concatenate, in process order, every process's rows of a batch of ``batch``: the whole batch, everywhere.

    Each process passes the leaves for its :func:`process_span` (numpy or
    JAX arrays, leading axis the span; every process the same tree, shapes
    and dtypes). The leaves are padded to the longest span and all-gathered
    (``multihost_utils.process_allgather``), then the padding is dropped.
    With one process the tree comes back unchanged. Every process must call
    it (it is a collective).
    """
    count = jax.process_count()
    if count == 1:
        return tree
    from jax.experimental import multihost_utils

    spans = [process_span(batch, i, count) for i in range(count)]
    longest = max(hi - lo for lo, hi in spans)
    mine = spans[jax.process_index()][1] - spans[jax.process_index()][0]

    def pad(leaf):
        leaf = np.asarray(leaf)
        if leaf.shape[:1] != (mine,):
            raise ValueError(f"gather: every leaf must have this process's {mine} rows first, got shape {leaf.shape}")
        return np.concatenate([leaf, np.zeros((longest - mine,) + leaf.shape[1:], leaf.dtype)])

    stacked = multihost_utils.process_allgather(jax.tree.map(pad, tree), tiled=False)
    return jax.tree.map(lambda g: np.concatenate([g[i, : hi - lo] for i, (lo, hi) in enumerate(spans)]), stacked)


def any_process(flag: bool) -> bool:
    """``flag`` or'ed over the processes (a collective with several; ``bool(flag)`` with one)."""
    if jax.process_count() == 1:
        return bool(flag)
    from jax.experimental import multihost_utils

    return bool(np.any(multihost_utils.process_allgather(np.asarray(bool(flag)))))


def constrain_batch(tree: Any, batch: int) -> Any:
    """Inside a jitted function: lay every leaf with ``batch`` leading rows over all devices of all processes.

    A sharding constraint (``jax.lax.with_sharding_constraint``) over a
    one-axis mesh of ``jax.devices()``; XLA partitions what is computed
    from the leaves accordingly (any batch size: uneven splits are padded
    by XLA) and inserts the reductions (a batch mean's gradient becomes an
    all-reduce). Other leaves (shared parameters) are left alone. With one
    process the tree comes back unchanged, so the one-process program is
    exactly what it was.
    """
    if jax.process_count() == 1:
        return tree
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    sharding = NamedSharding(Mesh(np.array(jax.devices()), ("batch",)), PartitionSpec("batch"))
    return jax.tree.map(
        lambda a: (
            jax.lax.with_sharding_constraint(a, sharding) if getattr(a, "ndim", 0) >= 1 and a.shape[0] == batch else a
        ),
        tree,
    )
