"""Checks every layer shares: arguments at the Python boundary, batch members, traced flags, memory.

One module for the checks that are not any one layer's own: a positive
number of seconds or steps, a state vector, a boolean flag; every member
of a batched pytree against its parameters' constraints (vectorised, one
numpy operation per field); the traced flags that turn a constraint broken
inside ``jit`` into NaN states rather than a silently wrong result; and the
memory a recorded trajectory will need. The simulator's own boundary
(:mod:`pendjax.sim.checks`), the tuning problem, robustness sweeps and the
benchmarks all use these; errors name the argument and what is wrong.
"""

from __future__ import annotations

import functools
import math
import numbers
import operator
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ._pytree import CONSTRAINTS, constrained_fields, is_dynamic, is_traced, real_array

__all__ = [
    "TrajectoryTooLarge",
    "positive_seconds",
    "positive_int",
    "real_scalar",
    "steps_for",
    "MAX_STEPS",
    "as_state",
    "check_dtype",
    "check_flag",
    "member_violations",
    "check_members",
    "check_batched_finite",
    "check_batched_states",
    "valid_flags",
    "available_memory",
    "check_memory",
]


class TrajectoryTooLarge(MemoryError, ValueError):
    """The requested trajectory would not fit in the memory available (also a ValueError: a bad argument)."""


# ------------------------------------------------------------------ scalars and horizons


def is_bool(value) -> bool:
    return isinstance(value, (bool, np.bool_)) or (
        hasattr(value, "dtype") and np.shape(value) == () and getattr(value, "dtype", None) == np.bool_
    )


def real_scalar(value, name: str, what: str) -> float:
    """``value`` as a float if it is a real number: Python, numpy and concrete 0-d JAX scalars pass."""
    if type(value) is float or type(value) is int:  # the common case, first: this runs on every eager call
        return float(value)
    if isinstance(value, jax.core.Tracer):
        raise ValueError(
            f"{name} is static (it fixes the compiled program): give a concrete number, not a traced value"
        )
    if is_bool(value) or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if isinstance(value, numbers.Real):
        return float(value)
    if hasattr(value, "dtype") and np.shape(value) == () and np.dtype(value.dtype).kind in "iuf":
        return float(value)
    raise ValueError(f"{name} must be {what}, got {type(value).__name__} {value!r}")


def positive_seconds(value: Any, name: str) -> float:
    """``value`` as a float if it is a positive, finite real number (numpy and 0-d JAX scalars included);
    else a ValueError naming ``name``."""
    v = real_scalar(value, name, "a positive number of seconds")
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    return v


def positive_int(value: Any, name: str) -> int:
    """``value`` as an int if it is a positive integer (numpy and 0-d JAX integers included); else a ValueError."""
    if type(value) is int and value >= 1:
        return value
    if isinstance(value, jax.core.Tracer):
        raise ValueError(
            f"{name} is static (it fixes the compiled program): give a concrete integer, not a traced value"
        )
    if is_bool(value):
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be a positive integer, got {type(value).__name__} {value!r}") from None
    if v < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(v)


#: More steps than this is a mistake (a duration in ms taken for s, say), not a simulation.


MAX_STEPS = 2**40


def steps_for(duration: Any, dt: float) -> int:
    """Steps of ``dt`` covering ``duration`` (rounded to the nearest); a clear error when that is none or absurd."""
    duration = positive_seconds(duration, "duration")
    ratio = duration / dt
    if not ratio < MAX_STEPS:
        raise ValueError(
            f"duration / dt = {duration:g} s / {dt:g} s is {ratio:.3g} steps, more than can be "
            "simulated: check the units of duration and dt"
        )
    n = int(round(ratio))
    if n < 1:
        raise ValueError(
            f"duration ({duration:g} s) is shorter than half a step (dt = {dt:g} s): there is no step "
            "to take; give a longer duration or a smaller dt"
        )
    return n


def as_state(x0: Any, name: str = "x0") -> np.ndarray | jax.Array:
    """``x0`` as an array (numpy for concrete values, as given when traced); a clear error for a non-numeric one.

    Lists, tuples, numpy and JAX arrays of integers or floats pass; bools,
    complex numbers, strings and ragged lists are errors naming ``name``.
    """
    if isinstance(x0, jax.Array):  # concrete or traced
        if np.dtype(x0.dtype).kind not in "iuf":
            raise ValueError(f"{name} must hold real numbers (one per state), got dtype {x0.dtype}")
        return x0
    try:
        arr = np.asarray(x0)
    except (ValueError, TypeError) as e:
        raise ValueError(
            f"{name} must be an array of real numbers (one per state), got {type(x0).__name__} ({e})"
        ) from None
    kind = arr.dtype.kind
    if kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers"}.get(kind, f"{arr.dtype} values")
        raise ValueError(f"{name} must hold real numbers (one per state), got {what}: {x0!r}"[:400])
    return arr


@functools.lru_cache(maxsize=64)
def _floating_dtype(x0_dtype, x64: bool):
    # jnp.result_type walks JAX's type lattice in Python (tens of microseconds): remembered per (dtype, x64 flag).
    return jnp.dtype(jnp.result_type(x0_dtype, float))


def check_dtype(dtype: Any, x0: Any) -> np.dtype:
    """The rollout's floating dtype: ``dtype`` if given (checked), else ``x0``'s promoted to floating."""
    if dtype is None:
        x0_dtype = x0.dtype if hasattr(x0, "dtype") else jnp.asarray(x0).dtype
        return _floating_dtype(np.dtype(x0_dtype), bool(jax.config.jax_enable_x64))  # type: ignore[attr-defined]  # options are dynamic attributes
    try:
        dt = jnp.dtype(dtype)
    except TypeError:
        raise ValueError(
            f"dtype must be a floating dtype (jnp.float32 or jnp.float64) or None, got {dtype!r}"
        ) from None
    if not jnp.issubdtype(dt, jnp.floating):
        raise ValueError(
            f"dtype must be a floating dtype (jnp.float32 or jnp.float64) or None, got {dt}: a rollout "
            "in it would round every state"
        )
    return dt


def check_flag(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
    return bool(value)


def _members_ok(ok, axis: int):
    """``ok`` (elementwise, batch along ``axis``) reduced to one bool per batch member."""
    return np.all(np.moveaxis(ok, axis, 0).reshape(ok.shape[axis], -1), axis=1)


def _first_bad(arr, axis: int):
    """``(i, n_bad, n)``: the first member of a batch with a non-finite entry, how many have one, of how many;
    None when every entry is finite."""
    ok = np.isfinite(arr)
    if ok.all():
        return None
    per_member = _members_ok(ok, axis)
    return int(np.argmin(per_member)), int((~per_member).sum()), per_member.size


def member_violations(tree: Any, axis: int = 0) -> list[tuple[str, str, tuple[np.ndarray, np.ndarray] | None]]:
    """The constrained parameters of a batched pytree that some members violate, by vectorised numpy.

    Returns a list of ``(field, expected, bad)``: ``field`` as
    ``"Class.name"``, ``expected`` the constraint in words (with its unit),
    and ``bad`` None when the value is not a real number, else
    ``(mask, values)`` with ``mask`` a bool array over the batch (``axis``)
    marking the members that violate it (a shared 0-d value marks all or
    none). Traced values are skipped.
    """
    out: list[tuple[str, str, tuple[np.ndarray, np.ndarray] | None]] = []
    for node, f, value in constrained_fields(tree):
        if is_traced(value):
            continue
        field = f"{type(node).__name__}.{f.name}"
        arr = real_array(value)
        if arr is None:
            out.append((field, "a real number", None))
            continue
        constraint = f.metadata["constraint"]
        test, expected = CONSTRAINTS[constraint]
        ok = np.isfinite(arr) & test(arr)
        if arr.ndim > axis:
            bad = ~_members_ok(ok, axis)
        else:
            bad = np.full((), not bool(np.all(ok)))
        if bad.any():
            unit = f" {f.metadata['unit']}" if f.metadata.get("unit") else ""
            out.append((field, f"finite and {expected}{unit}" if constraint != "finite" else "finite", (bad, arr)))
    return out


def check_members(tree: Any, axis: int | None, name: str) -> None:
    """A ValueError naming ``name`` and the first offending member if any member of a batched pytree
    violates a parameter constraint; every member is checked, as one numpy operation per field."""
    if axis is None:
        return
    for field, expected, found in member_violations(tree, axis):
        if found is None:
            raise ValueError(f"{name}: {field} must be a real number")
        bad, arr = found
        if bad.ndim == 0:
            raise ValueError(f"{name}: {field} must be {expected}, got {arr!r}"[:500])
        i = int(np.argmax(bad))
        value = np.take(arr, i, axis=axis) if arr.ndim > axis else arr
        raise ValueError(
            f"{name}: {field} must be {expected}; member {i} of the batch ({name}_axis={axis}) has "
            f"{np.asarray(value).tolist()!r} ({int(bad.sum())} of {bad.size} members are out of range)"
        )


def check_batched_finite(tree: Any, axis: int | None, name: str) -> None:
    """Every floating array leaf of a batched pytree (a batch of controllers: gains, weights) is finite in every
    member; a ValueError naming the leaf and the first member that is not. Vectorised; tracers are skipped."""
    if axis is None:
        return
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if not is_dynamic(leaf) or is_traced(leaf) or np.ndim(leaf) <= axis:
            continue
        arr = np.asarray(leaf)
        if arr.dtype.kind not in "fc":
            continue
        found = _first_bad(arr, axis)
        if found is not None:
            i, n_bad, n = found
            raise ValueError(
                f"{name}: {jax.tree_util.keystr(path) or 'a leaf'} must be finite; member {i} of the "
                f"batch ({name}_axis={axis}) is not ({n_bad} of {n} members)"
            )


def check_batched_states(x0: ArrayLike, axis: int | None, name: str = "x0") -> None:
    """Every member of a batch of initial states is finite (vectorised); a ValueError naming the first that is not."""
    if axis is None or is_traced(x0):
        return
    arr = np.asarray(x0)
    found = _first_bad(arr, axis)
    if found is not None:
        i, n_bad, n = found
        raise ValueError(
            f"{name} must be finite: member {i} of the batch ({name}_axis={axis}) is "
            f"{np.take(arr, i, axis=axis).tolist()} ({n_bad} of {n} members are not finite)"
        )


# ------------------------------------------------------------------ inside a trace: values become flags


_JNP_TESTS = {
    "finite": lambda v: jnp.isfinite(v),
    "positive": lambda v: jnp.isfinite(v) & (v > 0),
    "nonnegative": lambda v: jnp.isfinite(v) & (v >= 0),
    "nonpositive": lambda v: jnp.isfinite(v) & (v <= 0),
    "nonzero": lambda v: jnp.isfinite(v) & (v != 0),
}


def valid_flags(tree: Any, batch: int | None = None) -> jax.Array | None:
    """Whether every constrained parameter of ``tree`` holds, as a traced bool (None: nothing to check).

    Inside a compiled rollout the values cannot be checked at the boundary;
    the rollout turns a False into NaN states, so the caller's
    ``Trajectory.is_finite()`` (and the tuning loop's step rejection) sees
    it. With ``batch`` (the component layout) a condition of shape
    ``(batch,)`` stays per member and every other one is reduced.
    """
    conds = []
    for _, f, value in constrained_fields(tree):
        if not (is_dynamic(value) or isinstance(value, jax.core.Tracer)):
            continue
        v = jnp.asarray(value)
        if jnp.issubdtype(v.dtype, jnp.inexact) or jnp.issubdtype(v.dtype, jnp.integer):
            c = _JNP_TESTS[f.metadata["constraint"]](v)
            conds.append(c if batch is not None and c.shape == (batch,) else jnp.all(c))
    if not conds:
        return None
    ok = conds[0]
    for c in conds[1:]:
        ok = ok & c
    return ok


# ------------------------------------------------------------------ memory


#: Below this a trajectory is not worth asking the system about.


_MEMORY_FLOOR = 256 * 2**20


def available_memory() -> int | None:
    """Bytes the rollout's device can still allocate: free GPU/TPU memory, or the host's available memory
    (``MemAvailable``, within a cgroup's limit); None when unknown."""
    try:
        backend = jax.default_backend()
    except RuntimeError:
        return None
    if backend != "cpu":
        try:
            stats = jax.local_devices()[0].memory_stats() or {}
        except Exception:  # a backend without statistics
            return None
        if "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
        return None
    avail = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None
    try:  # a container's limit (cgroup v2)
        limit = open("/sys/fs/cgroup/memory.max").read().strip()
        if limit != "max":
            used = int(open("/sys/fs/cgroup/memory.current").read().strip())
            avail = min(avail, int(limit) - used)
    except (OSError, ValueError):
        pass
    return avail


def _bytes(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_memory(
    where: str, n_steps: int, save_every: int, state_dim: int, input_dim: int, dtype: Any, batch: int = 1
) -> None:
    """A :class:`TrajectoryTooLarge` before anything compiles when the recorded trajectory cannot fit.

    The estimate is what the rollout holds at its peak: the recorded states
    twice (the scan's output and the trajectory with the initial state in
    front), the inputs and the times, for every member of the batch. It
    depends only on shapes, so it holds inside a trace as well.
    """
    n_records = n_steps // save_every
    need = float(batch) * (n_records + 1) * (2 * state_dim + input_dim + 1) * 8  # at most 8 bytes a number
    if need < _MEMORY_FLOOR:
        return
    need = need / 8 * np.dtype(dtype).itemsize
    avail = available_memory()
    if avail is None or need <= avail:
        return
    what = f"{batch} rollouts × " if batch > 1 else ""
    raise TrajectoryTooLarge(
        f"{where}: n_steps = {n_steps} with save_every = {save_every} records {what}{n_records + 1} states of "
        f"{state_dim} (and {input_dim} input) in {jnp.dtype(dtype).name}: about {_bytes(need)}, more than the "
        f"{_bytes(max(avail, 0))} of memory available. Record fewer states with save_every (save_every = n_steps "
        "keeps only the first and the last), or split the batch into chunks (pendjax.robust.evaluate_batch(..., "
        "chunk_size=...) does it for you)"
    )


# ------------------------------------------------------------------ step size against the fastest mode


#: Largest ``|λ| dt`` on the negative real axis for which each integrator's step is stable.
