"""Checks at the Python boundary of the simulator: clear errors before anything compiles.

Plants and controllers are read through their protocols
(:func:`pendjax.plants.describe`, :func:`pendjax.controllers.as_controller`),
so objects that do not subclass pendjax's bases pass as long as they
provide what a rollout calls.

Three kinds of check:

* **errors at the boundary**, naming the argument and what is wrong with
  it, before anything compiles: shapes, horizons, parameter values (of every
  member of a batch, vectorised), memory the trajectory would need;
* **static facts inside a trace** (``jit``, ``vmap``, ``grad``): shapes and
  counts are checked as outside; values cannot be, so a parameter outside
  its constraint makes the trajectory NaN (:func:`valid_flags`), which
  :meth:`~pendjax.sim.Trajectory.is_finite` reports, instead of a silently
  wrong result;
* **warnings**: a step size beyond the integrator's stability limit for the
  closed loop's fastest linear mode (:class:`StepSizeWarning`).

What passed is remembered by identity for frozen objects, so the repeated
eager path pays for none of it twice.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import operator
import os
import warnings
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import (
    CONSTRAINTS,
    check_fields,
    constrained_fields,
    filter_jit,
    is_dynamic,
    is_frozen,
    is_traced,
    real_array,
    tracing,
)
from ..controllers.base import Controller, as_controller
from ..controllers.hybrid import AngleSwitch, EnergySupervisor
from ..controllers.reaction_wheel import UpDownSwitch
from ..controllers.state_feedback import StateFeedback
from ..plants.base import PlantInfo, describe
from ..signals import Zero
from .integrators import INTEGRATORS

__all__ = [
    "resolve",
    "check_single",
    "check_save_every",
    "check_members",
    "member_violations",
    "positive_seconds",
    "positive_int",
    "as_state",
    "check_memory",
    "available_memory",
    "fastest_mode",
    "valid_flags",
    "StepSizeWarning",
    "TrajectoryTooLarge",
    "STABILITY_LIMIT",
]


_T = TypeVar("_T")


class StepSizeWarning(RuntimeWarning):
    """The integration step is beyond the integrator's stability limit for the loop's fastest linear mode."""


class TrajectoryTooLarge(MemoryError, ValueError):
    """The requested trajectory would not fit in the memory available (also a ValueError: a bad argument)."""


# ------------------------------------------------------------------ scalars and horizons


def _is_bool(value) -> bool:
    return isinstance(value, (bool, np.bool_)) or (
        hasattr(value, "dtype") and np.shape(value) == () and getattr(value, "dtype", None) == np.bool_
    )


def _real_scalar(value, name: str, what: str) -> float:
    """``value`` as a float if it is a real number: Python, numpy and concrete 0-d JAX scalars pass."""
    if type(value) is float or type(value) is int:  # the common case, first: this runs on every eager call
        return float(value)
    if isinstance(value, jax.core.Tracer):
        raise ValueError(
            f"{name} is static (it fixes the compiled program): give a concrete number, not a traced value"
        )
    if _is_bool(value) or isinstance(value, (str, bytes)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    if isinstance(value, numbers.Real):
        return float(value)
    if hasattr(value, "dtype") and np.shape(value) == () and np.dtype(value.dtype).kind in "iuf":
        return float(value)
    raise ValueError(f"{name} must be {what}, got {type(value).__name__} {value!r}")


def positive_seconds(value: Any, name: str) -> float:
    """``value`` as a float if it is a positive, finite real number (numpy and 0-d JAX scalars included);
    else a ValueError naming ``name``."""
    v = _real_scalar(value, name, "a positive number of seconds")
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
    if _is_bool(value):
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


def check_t0(t0: _T) -> _T:
    """``t0`` as given if it is a real scalar (traced or not); a clear error otherwise."""
    if isinstance(t0, jax.core.Tracer):
        if np.shape(t0) != ():
            raise ValueError(f"t0 must be a scalar time in s, got shape {np.shape(t0)}")
        return t0
    v = _real_scalar(t0, "t0", "a finite number of seconds")
    if not math.isfinite(v):
        raise ValueError(f"t0 must be a finite number of seconds, got {t0!r}")
    return t0


_ZERO = Zero()


def resolve(
    controller: Any,
    x0: Any,
    duration: float | None,
    n_steps: int | None,
    dt: float,
    disturbance: Callable[[Any], Any] | None,
    dtype: Any,
) -> tuple[Controller, int, float, Callable[[Any], Any], np.dtype]:
    """Normalise the horizon, disturbance and dtype of a call; returns ``(controller, n_steps, dt, disturbance, dtype)``."""
    controller = as_controller(controller)
    dt = positive_seconds(dt, "dt")
    if (duration is None) == (n_steps is None):
        raise ValueError(
            "give exactly one of duration (s) and n_steps"
            + (f", not both (duration={duration!r}, n_steps={n_steps!r})" if duration is not None else "")
        )
    n_steps = steps_for(duration, dt) if duration is not None else positive_int(n_steps, "n_steps")
    if n_steps > MAX_STEPS:
        raise ValueError(f"n_steps = {n_steps} is more steps than can be simulated")
    disturbance = _ZERO if disturbance is None else disturbance
    if not callable(disturbance):
        raise ValueError(
            f"disturbance must be a signal, a callable d(t) (e.g. pendjax.Pulse), or None; "
            f"got {type(disturbance).__name__}"
        )
    return controller, n_steps, dt, disturbance, check_dtype(dtype, as_state(x0))


def check_method(method: Any) -> None:
    if not isinstance(method, str) or method not in INTEGRATORS:
        raise ValueError(f"method must be one of {sorted(INTEGRATORS)}, got {method!r}")


def check_flag(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
    return bool(value)


def check_save_every(save_every: Any, n_steps: int) -> int:
    """``save_every`` as an int if it is a positive integer dividing ``n_steps``; else a ValueError naming it."""
    try:
        value = positive_int(save_every, "save_every")
    except ValueError:
        value = None
    if value is None or n_steps % value:
        raise ValueError(f"save_every must be a positive integer dividing n_steps = {n_steps}, got {save_every!r}")
    return value


# ------------------------------------------------------------------ one closed loop


def check_single(
    plant: Any,
    controller: Any,
    x0: np.ndarray | jax.Array,
    dt: float,
    n_steps: int,
    method: str,
    disturbance: Any,
    *,
    plant_check: bool = True,
) -> PlantInfo:
    """Validate one closed loop (or one member of a batch); returns the plant's :class:`~pendjax.plants.PlantInfo`.

    A plant and controller that passed together are remembered by identity
    when both are frozen dataclasses (:func:`pendjax._pytree.is_frozen`), so a
    repeated call with the same objects checks only what changed: ``x0``,
    ``dt``, the method, the disturbance. (An array leaf changed in place is
    not seen.) Warns (:class:`StepSizeWarning`) when ``dt`` is beyond the
    integrator's stability limit for the loop's fastest linear mode.
    """
    check_method(method)
    passed: Any = _PASSED.get((id(plant), id(controller), plant_check))  # an entry of _PASSED or None: `hit` says which
    hit = passed is not None and passed[0]() is plant and passed[1]() is controller
    info, mode = (passed[2], passed[3]) if hit else (describe(plant), None)
    if np.shape(x0) != (info.state_dim,):
        names = getattr(plant, "state_names", None)
        raise ValueError(
            f"x0 must have shape ({info.state_dim},) for {info.name}"
            + (f" {tuple(names)}" if names else "")
            + f", got shape {np.shape(x0)}"
        )
    if not is_traced(x0) and not np.all(np.isfinite(np.asarray(x0, dtype=float))):
        raise ValueError(f"x0 must be finite, got {np.asarray(x0)}")
    if not hit:
        traced = tracing()
        # A user's check() may inspect values with jnp; inside a trace there are none to inspect.
        if plant_check and callable(getattr(plant, "check", None)) and not traced:
            plant.check()
        controller.check()
        check_signal(disturbance)
        _check_loop_fits(plant, info, controller, disturbance)
        if not traced:
            mode = fastest_mode(plant, controller, info)
            _remember(plant, controller, plant_check, info, mode, disturbance)
    elif passed[4]() is not disturbance:  # the pair passed, with another disturbance: check this one's fit
        check_signal(disturbance)
        _check_loop_fits(plant, info, controller, disturbance)
        passed[4] = _weak(disturbance)
    if controller.period is not None:
        ratio = controller.period / dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(f"controller period {controller.period} s must be a whole multiple of dt = {dt} s")
    if mode is not None:
        warn_if_step_unstable(mode, dt, method)
    return info


#: (id(plant), id(controller), plant_check) -> [weakref(plant), weakref(controller), PlantInfo, fastest mode,
#: weakref(the disturbance last checked with them)] of pairs that passed. Weak references: an entry dies with its
#: objects, and an id reused by a new object does not match.
_PASSED: dict = {}


def _remember(plant, controller, plant_check, info, mode, disturbance):
    if not (is_frozen(plant) and is_frozen(controller)) or is_traced(plant, controller):
        return
    key = (id(plant), id(controller), plant_check)
    try:
        refs = [
            weakref.ref(plant, lambda _: _PASSED.pop(key, None)),
            weakref.ref(controller, lambda _: _PASSED.pop(key, None)),
        ]
    except TypeError:  # an object without weak references (__slots__): checked every time
        return
    if len(_PASSED) > 4096:
        _PASSED.clear()
    _PASSED[key] = refs + [info, mode, _weak(disturbance)]


def _dead():
    return None


def _weak(obj):
    """A weak reference to a frozen, untraced ``obj`` (it cannot change), else a reference that matches nothing."""
    if not is_frozen(obj) or is_traced(obj):
        return _dead
    try:
        return weakref.ref(obj)
    except TypeError:
        return _dead


#: id(signal) -> weakref(signal) of frozen disturbances whose parameters passed.
_SIGNALS: dict = {}


def check_signal(disturbance: Any, name: str = "disturbance") -> None:
    """Validate a disturbance's constrained parameters (recursively: a :class:`~pendjax.Sum`'s parts too)."""
    entry = _SIGNALS.get(id(disturbance))
    if entry is not None and entry() is disturbance:
        return
    if is_traced(disturbance):
        return
    try:
        _check_nodes(disturbance)
    except ValueError as e:
        raise ValueError(f"{name}: {e}") from None
    if is_frozen(disturbance):
        key = id(disturbance)
        try:
            ref = weakref.ref(disturbance, lambda _: _SIGNALS.pop(key, None))
        except TypeError:
            return
        if len(_SIGNALS) > 4096:
            _SIGNALS.clear()
        _SIGNALS[key] = ref


def _check_nodes(tree):
    """:func:`~pendjax._pytree.check_fields` on every dataclass in ``tree`` (fields, tuples and lists of them)."""
    if dataclasses.is_dataclass(tree) and not isinstance(tree, type):
        check_fields(tree)
        for f in dataclasses.fields(tree):
            if not f.metadata.get("static"):
                _check_nodes(getattr(tree, f.name, None))
    elif isinstance(tree, (tuple, list)):
        for item in tree:
            _check_nodes(item)


def _structure_key(*trees):
    """What the fit check depends on: the types, tree structures and leaf shapes, not the values."""

    def avals(tree):
        leaves, treedef = jax.tree.flatten(tree)
        return (
            type(tree),
            treedef,
            tuple(
                (np.shape(leaf), str(getattr(leaf, "dtype", type(leaf)))) if is_dynamic(leaf) else leaf
                for leaf in leaves
            ),
        )

    return tuple(avals(t) for t in trees)


_FITS_CHECKED: set = set()


def _check_loop_fits(plant, info, controller, disturbance):
    """Trace the loop once on the plant's state shape (controller, disturbance, dynamics): a mismatch is a clear
    error here, not deep in a scan.

    A structure that passed is remembered, so repeated calls with new values do not pay for the trace again.
    """
    try:
        key = _structure_key(plant, controller, disturbance)
        hash(key)
    except TypeError:  # an unhashable static field: check every time
        key = None
    if key is not None and key in _FITS_CHECKED:
        return
    x = jax.ShapeDtypeStruct((info.state_dim,), jnp.result_type(float))

    def first_input(x):
        z = controller.init(x)
        return controller.update(0.0, x, z)[0] if controller.period is not None else controller.output(0.0, x, z)

    try:
        u = jax.eval_shape(first_input, x)
    except (TypeError, ValueError, IndexError) as e:
        raise ValueError(
            f"controller {_name(controller)} does not fit {info.name} (state of shape ({info.state_dim},)): {e}"
        ) from None
    if not hasattr(u, "shape") or u.shape not in ((info.input_dim,), ()):
        raise ValueError(
            f"controller {_name(controller)} returns an input of shape {getattr(u, 'shape', u)}; "
            f"{info.name} takes ({info.input_dim},)"
        )
    try:
        d = jax.eval_shape(lambda t: disturbance(t), jax.ShapeDtypeStruct((), jnp.result_type(float)))
    except Exception as e:  # a user's callable: whatever it raises, it cannot be called as d(t)
        raise ValueError(
            f"disturbance {type(disturbance).__name__} cannot be called as d(t) with a scalar time: "
            f"{type(e).__name__}: {e}"
        ) from None
    try:
        dx = jax.eval_shape(lambda x, u, d: plant.dynamics(x, u, d), x, u, d)
    except (TypeError, ValueError, IndexError) as e:
        batched = _array_fields(plant)
        hint = (
            f" (its field(s) {batched} are arrays: batch plants with simulate_batch(..., plant_axis=0))"
            if batched
            else ""
        )
        raise ValueError(
            f"plant {info.name}: dynamics(x, u, d) fails for x of shape ({info.state_dim},), u of "
            f"shape {u.shape} and a disturbance of shape {getattr(d, 'shape', d)}{hint}: "
            f"{str(e)[:300]}"
        ) from None
    if getattr(dx, "shape", None) != (info.state_dim,):
        batched = _array_fields(plant)
        hint = (
            f"; its field(s) {batched} are arrays: batch plants with simulate_batch(..., plant_axis=0)"
            if batched
            else ""
        )
        hint += (
            f"; the disturbance returns shape {d.shape}, the plant expects a scalar"
            if getattr(d, "shape", ()) != () and not batched
            else ""
        )
        raise ValueError(
            f"plant {info.name}: dynamics returns shape {getattr(dx, 'shape', dx)}, expected ({info.state_dim},){hint}"
        )
    if key is not None:
        if len(_FITS_CHECKED) > 4096:
            _FITS_CHECKED.clear()
        _FITS_CHECKED.add(key)


def _array_fields(plant) -> list:
    """Fields of a pendjax plant (scalar parameters) that hold arrays: a batch given where one plant is expected."""
    if not dataclasses.is_dataclass(plant):
        return []
    return [
        f.name
        for f in dataclasses.fields(plant)
        if f.metadata.get("constraint") is not None and np.ndim(getattr(plant, f.name)) > 0
    ]


def _name(controller):
    law = getattr(controller, "law", None)
    return type(law).__name__ if type(controller).__name__ == "_Adapted" else type(controller).__name__


# ------------------------------------------------------------------ batches: every member, vectorised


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
STABILITY_LIMIT = {"rk4": 2.785, "euler": 2.0}


def warn_if_step_unstable(mode: tuple[float, str], dt: float, method: str) -> None:
    rate, what = mode
    limit = STABILITY_LIMIT.get(method)
    if limit is None or not rate * dt > limit:
        return
    warnings.warn(
        f"dt = {dt:g} s is beyond {method}'s stability limit for {what}: its fastest linear mode at the upright "
        f"equilibrium is {rate:.4g} 1/s, so |λ| dt = {rate * dt:.3g} > {limit} and the integration diverges "
        f"whatever the physics (results are numerical noise); use dt < {limit / rate:.3g} s",
        StepSizeWarning,
        stacklevel=4,
    )


def fastest_mode(plant: Any, controller: Any, info: PlantInfo) -> tuple[float, str] | None:
    """``(|λ|max, what)`` of the loop linearised at upright, or None where that cannot be had cheaply.

    The closed loop ``A - B K`` where the controller's linear gain at
    upright is known (state feedback, and switches whose stabiliser is
    state feedback); otherwise (and for sampled laws, whose input is held
    over each step) the plant's own ``A``. ``A, B`` come from the plant's
    ``linear_model()`` (closed form, numpy) where it has one, else from one
    compiled Jacobian per plant structure. Concrete values only; any
    failure means no warning, never an error.
    """
    try:
        AB = _linear_model(plant, info)
        if AB is None:
            return None
        A, B = AB
        K = None if controller.period is not None else _feedback_gain(controller)
        what = f"the plant {info.name}"
        if K is not None and K.shape == (B.shape[1], A.shape[0]):
            A, what = A - B @ K, f"the closed loop of {info.name} and {_name(controller)}"
        eig = np.linalg.eigvals(A)
        if not np.all(np.isfinite(eig)):
            return None
        return float(np.max(np.abs(eig))), what
    except Exception:  # a warning that cannot be computed is no reason to fail a simulation
        return None


def _linear_model(plant, info):
    own = getattr(plant, "linear_model", None)
    if callable(own):
        A, B = own()
        return np.asarray(A, float), np.asarray(B, float)
    if is_traced(plant):
        return None
    try:
        key = _structure_key(plant)
        hash(key)
    except TypeError:
        key = None
    if key in _NO_JACOBIAN:
        return None
    try:
        x = plant.upright() if callable(getattr(plant, "upright", None)) else jnp.zeros(info.state_dim)
        A, B = _jacobians(plant, jnp.asarray(x, float), jnp.zeros(info.input_dim))
        return np.asarray(A, float).reshape(info.state_dim, info.state_dim), np.asarray(B, float).reshape(
            info.state_dim, info.input_dim
        )
    except Exception:  # not differentiable by jacfwd (a custom_vjp, a while loop): no linear model to warn from
        if key is not None:
            _NO_JACOBIAN.add(key)
        return None


#: Structures of plants whose Jacobian failed: not traced again.
_NO_JACOBIAN: set = set()


@filter_jit
def _jacobians(plant, x, u):
    """``(∂f/∂x, ∂f/∂u)`` at ``(x, u)``: one small program per plant structure (plants without ``linear_model``)."""
    return jax.jacfwd(lambda xx, uu: plant.dynamics(xx, uu, 0.0), argnums=(0, 1))(x, u)


def _feedback_gain(controller):
    """The controller's linear gain ``K`` at upright (``u ≈ -K x``); None when it is not known without a Jacobian."""
    if isinstance(controller, StateFeedback):
        return np.atleast_2d(np.asarray(controller.K, float))
    if isinstance(controller, (AngleSwitch, EnergySupervisor)):
        return _feedback_gain(controller.stabilizer)
    if isinstance(controller, UpDownSwitch) and not controller.compensate_friction:
        return np.atleast_2d(np.asarray(controller.K_up, float))
    return None
