"""Fixed-step explicit integrators on pytree states, as objects.

An integrator is any object with a method ``step(f, t, y, dt) -> (y_next, aux)``,
where ``f(t, y) -> (ẏ, aux)`` is the closed loop's vector field and ``aux`` is
its value at the first stage, ``(t, y)`` (the rollout records the control
input there without evaluating the law twice). pendjax ships :class:`RK4` and
:class:`Euler`; a user's own (a Heun step, a Runge–Kutta tableau) goes through
the same door, as diffrax takes ``solver=Tsit5()``::

    @dataclasses.dataclass(frozen=True)
    class Heun:
        def step(self, f, t, y, dt):
            k1, aux = f(t, y)
            k2, _ = f(t + dt, jax.tree.map(lambda yi, ki: yi + dt * ki, y, k1))
            return jax.tree.map(lambda yi, a, b: yi + 0.5 * dt * (a + b), y, k1, k2), aux

    pendjax.simulate(plant, controller, x0, duration=2.0, method=Heun())

The integrator is part of the compilation key (a static argument of the
jitted rollout), so it must be hashable; a frozen dataclass is, and is equal
by value, so two ``RK4()`` instances share one compiled program. The strings
``"rk4"`` and ``"euler"`` are accepted wherever ``method`` is, and parsed once
into these objects (:func:`as_integrator`).

The step functions :func:`rk4_step` and :func:`euler_step`, and
:data:`INTEGRATORS` (name -> step function), stay for code written against them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, runtime_checkable

import jax

__all__ = ["Integrator", "RK4", "Euler", "as_integrator", "euler_step", "rk4_step", "INTEGRATORS", "BUILTIN"]


def _axpy(a, x, y):
    return jax.tree.map(lambda xi, yi: yi + a * xi, x, y)


def euler_step(f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
    """Forward Euler: ``y + dt f(t, y)``."""
    k1, aux = f(t, y)
    return _axpy(dt, k1, y), aux


def rk4_step(f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
    """Classical fourth-order Runge–Kutta step."""
    k1, aux = f(t, y)
    k2, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k1, y))
    k3, _ = f(t + 0.5 * dt, _axpy(0.5 * dt, k2, y))
    k4, _ = f(t + dt, _axpy(dt, k3, y))
    y_next = jax.tree.map(lambda yi, a, b, c, d: yi + (dt / 6.0) * (a + 2.0 * b + 2.0 * c + d), y, k1, k2, k3, k4)
    return y_next, aux


@runtime_checkable
class Integrator(Protocol):
    """What a rollout needs of an integrator: one fixed step.

    Optional attributes, read where present: ``name`` (used in messages) and
    ``stability_limit`` (the largest ``|λ| dt`` on the negative real axis for
    which the step is stable; the boundary's step-size warning uses it).
    """

    def step(self, f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
        """``(y_next, aux)``: ``y`` advanced by ``dt`` under ``f(t, y) -> (ẏ, aux)``, and ``aux`` at ``(t, y)``."""
        ...


@dataclasses.dataclass(frozen=True)
class RK4:
    """The classical fourth-order Runge–Kutta method (four evaluations of the vector field per step).

    Attributes
    ----------
    name : str
        ``"rk4"``, the name ``method`` also accepts.
    stability_limit : float
        Largest ``|λ| dt`` on the negative real axis for which the step is
        stable: 2.785 (the real root of ``|1 + z + z²/2 + z³/6 + z⁴/24| = 1``).
    imaginary_stability_limit : float
        The same on the imaginary axis (undamped oscillation): ``2√2`` ≈ 2.828.
    """

    name: ClassVar[str] = "rk4"
    stability_limit: ClassVar[float] = 2.785
    imaginary_stability_limit: ClassVar[float] = 2.828

    def step(self, f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
        """One step (:func:`rk4_step`): ``(y_next, aux)``, ``aux`` from the first stage."""
        return rk4_step(f, t, y, dt)


@dataclasses.dataclass(frozen=True)
class Euler:
    """Forward Euler, ``y + dt f(t, y)`` (one evaluation per step, first order).

    Attributes
    ----------
    name : str
        ``"euler"``, the name ``method`` also accepts.
    stability_limit : float
        Largest ``|λ| dt`` on the negative real axis for which the step is stable: 2.
    imaginary_stability_limit : float
        0: an undamped oscillation grows at any step.
    """

    name: ClassVar[str] = "euler"
    stability_limit: ClassVar[float] = 2.0
    imaginary_stability_limit: ClassVar[float] = 0.0

    def step(self, f: Callable, t: float | jax.Array, y: Any, dt: float | jax.Array) -> tuple[Any, Any]:
        """One step (:func:`euler_step`): ``(y_next, aux)``."""
        return euler_step(f, t, y, dt)


#: The shipped integrators by the names ``method`` accepts.
BUILTIN: dict[str, Integrator] = {"rk4": RK4(), "euler": Euler()}


class _Integrators(dict):
    """Name -> step function. Looking up an integrator object (not a name) gives its bound ``step``: a bridge
    for code that still indexes this table with whatever ``method`` holds."""

    def __missing__(self, key: Any) -> Callable:
        step = getattr(key, "step", None)
        if isinstance(key, str) or not callable(step):
            raise KeyError(key)
        return step


#: Name -> step function (``"rk4"``: :func:`rk4_step`, ``"euler"``: :func:`euler_step`).
INTEGRATORS: dict[str, Callable] = _Integrators(rk4=rk4_step, euler=euler_step)


def as_integrator(method: Any) -> Integrator:
    """``method`` as an integrator object: a name (``"rk4"``, ``"euler"``) parsed, an object checked.

    Parameters
    ----------
    method : str or integrator
        A name of :data:`BUILTIN`, or any hashable object with a callable
        ``step(f, t, y, dt)``.

    Returns
    -------
    Integrator
        The shipped instance for a name (``as_integrator("rk4") == RK4()``),
        the object itself otherwise.

    Raises
    ------
    ValueError
        Naming ``method`` and the allowed values: an unknown name, an object
        without a callable ``step``, or one that is not hashable (it is part
        of the compilation key).
    """
    if isinstance(method, str):
        try:
            return BUILTIN[method]
        except KeyError:
            raise ValueError(
                f"method must be one of {sorted(BUILTIN)}, got {method!r} (or an integrator object with a "
                "step(f, t, y, dt) method, such as pendjax.sim.RK4())"
            ) from None
    if isinstance(method, type):
        raise ValueError(
            f"method must be one of {sorted(BUILTIN)} or an integrator object, got {method!r}, a class: pass an "
            f"instance ({method.__name__}())"
        )
    if not callable(getattr(method, "step", None)):
        raise ValueError(
            f"method must be one of {sorted(BUILTIN)} or an integrator object with a step(f, t, y, dt) method "
            f"(pendjax.sim.RK4(), pendjax.sim.Euler(), or your own), got {method!r} ({type(method).__name__})"
        )
    try:
        hash(method)
    except TypeError:
        raise ValueError(
            f"method: the integrator {type(method).__name__} must be hashable (it is part of the compilation "
            "key); make it a frozen dataclass (@dataclasses.dataclass(frozen=True))"
        ) from None
    return method


def check_name(integrator: Any) -> str | None:
    """The name of a shipped integrator (``"rk4"``, ``"euler"``) if ``integrator`` is one (equal to it, not merely
    named alike), else None: a user's own, fingerprinted by its repr instead."""
    name = getattr(integrator, "name", None)
    return name if isinstance(name, str) and BUILTIN.get(name) == integrator else None
