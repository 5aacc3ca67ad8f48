"""The controller interface: parameters as a pytree, pure steps, internal state.

A controller is a frozen pytree dataclass. The simulator calls it in one of
two modes, chosen by its ``period``:

* **continuous** (``period is None``): ``output(t, x, z)`` is evaluated at
  every integrator stage, and an internal state ``z`` (an observer, a filter)
  evolves by ``derivative(t, x, z, u)`` integrated together with the plant;
* **sampled** (``period = T0``): ``update(t, x, z) -> (u, z_next)`` is called
  at ``t = k T0`` and ``u`` is held (zero-order hold) until the next sample;
  ``z`` is a discrete-time state (the last input, an estimate).

Controllers see the full plant state ``x``; those that use only measurements
apply their own output map to it, which keeps the interface one function.

This is a protocol, not a class hierarchy: any pytree with ``output`` (or
``update`` and a ``period``) is a controller; :func:`as_controller` supplies
the defaults of :class:`Controller` to objects that do not subclass it.
"""

from __future__ import annotations

import dataclasses
import weakref
from typing import Any, Self

import jax
import jax.numpy as jnp

from .._pytree import check_fields, pytree_dataclass, static_field, tracing

__all__ = ["Controller", "Sampled", "as_controller"]


class Controller:
    """Base class of all control laws (sign convention ``u = -K x``).

    Subclasses implement :meth:`output` (continuous laws) or :meth:`update`
    (sampled laws); the defaults make every continuous, stateless law usable
    in both modes.
    """

    #: Sampling period in s; ``None`` for a continuous-time law.
    period: float | None = None

    @property
    def elementwise(self) -> bool:
        """True if :meth:`output` also takes a state as a tuple of (B,) component arrays
        (and returns (m, B)), with no internal state; see :attr:`pendjax.plants.Plant.elementwise`."""
        return False

    def init(self, x0: jax.Array) -> Any:
        """Initial internal state ``z0`` for plant state ``x0`` (default: none, ``()``)."""
        return ()

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        """Control input ``u``, shape (m,), at time ``t`` for plant state ``x`` and internal state ``z``."""
        raise NotImplementedError(f"{type(self).__name__} defines no continuous output")

    def derivative(self, t: float | jax.Array, x: jax.Array, z: Any, u: jax.Array) -> Any:
        """``ż`` of a continuous-time internal state (default: constant)."""
        return jax.tree.map(jnp.zeros_like, z)

    def update(self, t: float | jax.Array, x: jax.Array, z: Any) -> tuple[jax.Array, Any]:
        """Sampled step: ``(u, z_next)`` at a sampling instant (default: ``(output, z)``)."""
        return self.output(t, x, z), z

    def check(self) -> Self:
        """Validate the parameters at the Python boundary; return ``self``.

        Checks every constrained field (:func:`~pendjax._pytree.param`) and,
        recursively, every field that has a ``check`` (models, saturations,
        inner controllers). Traced values are skipped.
        """
        check_fields(self)
        for f in dataclasses.fields(self):  # type: ignore[arg-type]  # every concrete law is a dataclass
            value = getattr(self, f.name)
            if callable(getattr(value, "check", None)):
                value.check()
        return self

    def replace(self, **changes: Any) -> Self:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]  # every concrete law is a dataclass


@pytree_dataclass
class Sampled(Controller):
    """Run a continuous law as a sampled controller with zero-order hold.

    Parameters
    ----------
    law : Controller
        A continuous law; it is evaluated only at ``t = k · period``.
    period : float
        Sampling period in s (static: it fixes the loop structure). It must be
        a whole number of integration steps.
    """

    law: Controller
    period: float = static_field()

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and self.period > 0):
            raise ValueError(f"Sampled.period must be a positive number of seconds, got {self.period!r}")

    def init(self, x0: jax.Array) -> Any:
        return self.law.init(x0)

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        return self.law.output(t, x, z)


@pytree_dataclass
class _Adapted(Controller):
    """A duck-typed controller with :class:`Controller`'s defaults for what it does not define."""

    law: Any
    period: float | None = static_field(default=None)

    @property
    def elementwise(self) -> bool:
        return bool(getattr(self.law, "elementwise", False))

    def init(self, x0: jax.Array) -> Any:
        return self.law.init(x0) if callable(getattr(self.law, "init", None)) else ()

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        if not callable(getattr(self.law, "output", None)):
            raise NotImplementedError(f"{type(self.law).__name__} defines no continuous output")
        return self.law.output(t, x, z)

    def derivative(self, t: float | jax.Array, x: jax.Array, z: Any, u: jax.Array) -> Any:
        if callable(getattr(self.law, "derivative", None)):
            return self.law.derivative(t, x, z, u)
        return jax.tree.map(jnp.zeros_like, z)

    def update(self, t: float | jax.Array, x: jax.Array, z: Any) -> tuple[jax.Array, Any]:
        if callable(getattr(self.law, "update", None)):
            return self.law.update(t, x, z)
        return self.output(t, x, z), z

    def check(self) -> Self:
        if callable(getattr(self.law, "check", None)) and not tracing():
            self.law.check()
        return self


def as_controller(obj: Any, name: str = "controller") -> Controller:
    """``obj`` itself if it is a :class:`Controller`, else ``obj`` with the protocol's defaults.

    The protocol: ``output(t, x, z) -> u`` (a continuous law) or
    ``update(t, x, z) -> (u, z_next)`` with a ``period`` in s (a sampled
    one); optionally ``init(x0) -> z0``, ``derivative(t, x, z, u) -> ż`` and
    ``check()``. A plain function of the state is not a controller: wrap it
    in :class:`~pendjax.controllers.Policy`.

    Raises
    ------
    ValueError
        Naming ``name``, when ``obj`` has neither ``output`` nor ``update``.
    """
    if isinstance(obj, Controller):
        return obj
    has_output, has_update = callable(getattr(obj, "output", None)), callable(getattr(obj, "update", None))
    if not (has_output or has_update):
        hint = " (a function of the state? wrap it: pendjax.controllers.Policy(fn))" if callable(obj) else ""
        raise ValueError(
            f"{name} must be a controller: an object with output(t, x, z) -> u, or update(t, x, z) "
            f"-> (u, z) and a period; got {type(obj).__name__}{hint}"
        )
    period = getattr(obj, "period", None)
    if has_update and not has_output and period is None:
        raise ValueError(
            f"{name} ({type(obj).__name__}) defines update() but no period: a sampled law needs "
            "its sampling period in s"
        )
    # The same wrapper for the same (immutable) object, so that checks and conversions remembered by
    # identity downstream (pendjax.sim) apply to users' controllers as to ours.
    key = id(obj)
    cached = _ADAPTED.get(key)
    if cached is not None and cached[0]() is obj and cached[1].period == period:
        return cached[1]
    adapted = _Adapted(obj, period)
    if not any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(obj)):
        try:
            ref = weakref.ref(obj, lambda _: _ADAPTED.pop(key, None))
        except TypeError:  # no weak references: a new wrapper each time
            return adapted
        if len(_ADAPTED) > 4096:
            _ADAPTED.clear()
        _ADAPTED[key] = (ref, adapted)
    return adapted


#: id(obj) -> (weakref(obj), its _Adapted wrapper); see as_controller.
_ADAPTED: dict = {}
