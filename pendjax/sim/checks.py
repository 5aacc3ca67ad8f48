"""Checks at the Python boundary of the simulator: clear errors before anything compiles.

Plants and controllers are read through their protocols
(:func:`pendjax.plants.describe`, :func:`pendjax.controllers.as_controller`),
so objects that do not subclass pendjax's bases pass as long as they
provide what a rollout calls. Inside ``jit`` only the static facts (shapes,
counts) can be checked; values are skipped.
"""

from __future__ import annotations

import math
import numbers
import weakref

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import is_dynamic, is_frozen, is_traced, tracing
from ..controllers.base import as_controller
from ..plants.base import describe
from ..signals import Zero
from .integrators import INTEGRATORS
from .trajectory import n_steps_for

__all__ = ["resolve", "check_single", "check_save_every", "positive_seconds"]


def positive_seconds(value, name: str) -> float:
    """``value`` as a float if it is a positive, finite real number (numpy scalars included); else a ValueError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real) or not math.isfinite(value) \
            or not value > 0:
        raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
    return float(value)


_ZERO = Zero()


def resolve(controller, x0, duration, n_steps, dt, disturbance, dtype):
    """Normalise the horizon, disturbance and dtype of a call; returns ``(controller, n_steps, dt, disturbance, dtype)``."""
    controller = as_controller(controller)
    dt = positive_seconds(dt, "dt")
    if (duration is None) == (n_steps is None):
        raise ValueError("give exactly one of duration (s) and n_steps")
    if duration is not None:
        n_steps = n_steps_for(positive_seconds(duration, "duration"), dt)
    if isinstance(n_steps, (bool, np.bool_)) or not isinstance(n_steps, numbers.Integral) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
    disturbance = _ZERO if disturbance is None else disturbance
    if not callable(disturbance):
        raise ValueError(f"disturbance must be a signal, a callable d(t) (e.g. pendjax.Pulse), or None; "
                         f"got {type(disturbance).__name__}")
    if dtype is None:
        dtype = jnp.result_type(x0.dtype if hasattr(x0, "dtype") else jnp.asarray(x0).dtype, float)
    return controller, int(n_steps), dt, disturbance, jnp.dtype(dtype)


def check_single(plant, controller, x0, dt, n_steps, method, disturbance, *, plant_check=True):
    """Validate one closed loop (or one member of a batch); returns the plant's :class:`~pendjax.plants.PlantInfo`.

    A plant and controller that passed together are remembered by identity
    when both are frozen dataclasses (:func:`pendjax._pytree.is_frozen`), so a
    repeated call with the same objects checks only what changed: ``x0``,
    ``dt``, the method. (An array leaf changed in place is not seen.)
    """
    if method not in INTEGRATORS:
        raise ValueError(f"method must be one of {sorted(INTEGRATORS)}, got {method!r}")
    passed = _PASSED.get((id(plant), id(controller), plant_check))
    info = passed[2] if passed is not None and passed[0]() is plant and passed[1]() is controller else None
    fresh = info is None
    if fresh:
        info = describe(plant)
    if np.shape(x0) != (info.state_dim,):
        names = getattr(plant, "state_names", None)
        raise ValueError(
            f"x0 must have shape ({info.state_dim},) for {info.name}" + (f" {tuple(names)}" if names else "")
            + f", got shape {np.shape(x0)}")
    if not is_traced(x0) and not np.all(np.isfinite(np.asarray(x0, dtype=float))):
        raise ValueError(f"x0 must be finite, got {np.asarray(x0)}")
    if fresh:
        traced = tracing()
        # A user's check() may inspect values with jnp; inside a trace there are none to inspect.
        if plant_check and callable(getattr(plant, "check", None)) and not traced:
            plant.check()
        controller.check()
        _check_controller_fits(plant, info, controller)
        if not traced:
            _remember(plant, controller, plant_check, info)
    if controller.period is not None:
        ratio = controller.period / dt
        if abs(ratio - round(ratio)) > 1e-9 * max(1.0, ratio) or round(ratio) < 1:
            raise ValueError(f"controller period {controller.period} s must be a whole multiple of dt = {dt} s")
    return info


#: (id(plant), id(controller), plant_check) -> (weakref(plant), weakref(controller), PlantInfo) of pairs that
#: passed. Weak references: an entry dies with its objects, and an id reused by a new object does not match.
_PASSED: dict = {}


def _remember(plant, controller, plant_check, info):
    if not (is_frozen(plant) and is_frozen(controller)) or is_traced(plant, controller):
        return
    key = (id(plant), id(controller), plant_check)
    try:
        refs = (weakref.ref(plant, lambda _: _PASSED.pop(key, None)),
                weakref.ref(controller, lambda _: _PASSED.pop(key, None)))
    except TypeError:  # an object without weak references (__slots__): checked every time
        return
    if len(_PASSED) > 4096:
        _PASSED.clear()
    _PASSED[key] = refs + (info,)


def check_save_every(save_every, n_steps):
    if isinstance(save_every, (bool, np.bool_)) or not isinstance(save_every, numbers.Integral) \
            or save_every < 1 or n_steps % save_every:
        raise ValueError(f"save_every must be a positive integer dividing n_steps = {n_steps}, got {save_every!r}")


def _structure_key(plant, controller):
    """What the fit check depends on: the types, tree structures and leaf shapes, not the values."""
    def avals(tree):
        leaves, treedef = jax.tree.flatten(tree)
        return treedef, tuple((np.shape(leaf), str(getattr(leaf, "dtype", type(leaf)))) if is_dynamic(leaf) else leaf
                              for leaf in leaves)

    return type(plant), avals(plant), avals(controller)


_FITS_CHECKED: set = set()


def _check_controller_fits(plant, info, controller):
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
    x = jax.ShapeDtypeStruct((info.state_dim,), jnp.result_type(float))

    def first_input(x):
        z = controller.init(x)
        return controller.update(0.0, x, z)[0] if controller.period is not None else controller.output(0.0, x, z)

    try:
        u = jax.eval_shape(first_input, x)
    except (TypeError, ValueError, IndexError) as e:
        raise ValueError(f"controller {_name(controller)} does not fit {info.name} "
                         f"(state of shape ({info.state_dim},)): {e}") from None
    if not hasattr(u, "shape") or u.shape not in ((info.input_dim,), ()):
        raise ValueError(f"controller {_name(controller)} returns an input of shape {getattr(u, 'shape', u)}; "
                         f"{info.name} takes ({info.input_dim},)")
    if key is not None:
        if len(_FITS_CHECKED) > 4096:
            _FITS_CHECKED.clear()
        _FITS_CHECKED.add(key)


def _name(controller):
    law = getattr(controller, "law", None)
    return type(law).__name__ if type(controller).__name__ == "_Adapted" else type(controller).__name__
