"""Checks at the Python boundary of the simulator: clear errors before anything compiles.

The checks other layers share (seconds, counts, batch members, traced
flags, memory) live in :mod:`pendjax.validation`; this module is the
simulator's own boundary built on them.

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
import math
import warnings
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import (
    check_fields,
    filter_jit,
    is_dynamic,
    is_frozen,
    is_traced,
    tracing,
)
from ..controllers.base import Controller, as_controller
from ..controllers.hybrid import AngleSwitch, EnergySupervisor
from ..controllers.reaction_wheel import UpDownSwitch
from ..controllers.state_feedback import StateFeedback
from ..plants.base import PlantInfo, describe
from ..signals import Zero
from ..validation import (  # the shared checks, also importable from here as before
    MAX_STEPS,
    TrajectoryTooLarge,
    as_state,
    available_memory,
    check_batched_finite,
    check_batched_states,
    check_dtype,
    check_flag,
    check_members,
    check_memory,
    member_violations,
    positive_int,
    positive_seconds,
    real_scalar,
    steps_for,
    valid_flags,
)
from .integrators import RK4, Euler, as_integrator

__all__ = [
    "check_dtype",
    "check_batched_finite",
    "check_batched_states",
    "check_flag",
    "real_scalar",
    "steps_for",
    "MAX_STEPS",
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


def check_t0(t0: _T) -> _T:
    """``t0`` as given if it is a real scalar (traced or not); a clear error otherwise."""
    if isinstance(t0, jax.core.Tracer):
        if np.shape(t0) != ():
            raise ValueError(f"t0 must be a scalar time in s, got shape {np.shape(t0)}")
        return t0
    v = real_scalar(t0, "t0", "a finite number of seconds")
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


def check_method(method: Any) -> Any:
    """The integrator object for ``method`` (a name, or an object with ``step``); a ValueError naming ``method``."""
    return as_integrator(method)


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
    method: Any,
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
    integrator = check_method(method)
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
        warn_if_step_unstable(mode, dt, integrator)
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


#: Largest ``|λ| dt`` on the negative real axis for which each shipped integrator's step is stable (from the objects).
STABILITY_LIMIT: dict[str, float] = {cls.name: cls.stability_limit for cls in (RK4, Euler)}


def warn_if_step_unstable(mode: tuple[float, str], dt: float, integrator: Any) -> None:
    """A :class:`StepSizeWarning` when ``|λ| dt`` of the loop's fastest mode is beyond the integrator's
    ``stability_limit`` (an integrator without one, a user's own, is not judged)."""
    rate, what = mode
    integrator = as_integrator(integrator)
    limit = getattr(integrator, "stability_limit", None)
    method = getattr(integrator, "name", type(integrator).__name__)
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
