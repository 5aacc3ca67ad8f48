"""Gradient estimators for the tuning loop: the analytic gradient, robust aggregations, zeroth order.

An estimator is any callable ``estimator(batch, trainable, key) -> (loss,
gradient)`` with a ``rollouts(batch_size) -> int`` method (what one step
costs, for comparisons on a rollout budget). ``batch`` is a
:class:`BatchLoss`: the step's smooth batch loss, its per-trajectory costs
and gradients, and the hard batch loss, all for the step's draw.

* :class:`Analytic`: reverse mode through the smooth rollouts (the default).
* :class:`RobustAggregate`: per-trajectory gradients combined by an
  aggregation object, so that a few chaotic rollouts (a swing-up that just
  fails to catch) cannot dominate the step: :class:`TrimmedMean`,
  :class:`Median`, :class:`ClippedMean` (norm clipping), or any callable
  :class:`Aggregation` of the per-trajectory gradients. Their numbers are
  pytree leaves, as an optax transformation's hyperparameters can be: a
  second run with another fraction compiles nothing.
* :class:`AntitheticSmoothing`: a zeroth-order estimate of the gradient of
  the Gaussian-smoothed loss from ``2 N`` perturbed evaluations, on the
  smooth or on the hard closed loop; no derivative of the rollout at all.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, Protocol, cast

import jax
import jax.numpy as jnp

from .._pytree import combine, is_traced, register_fields


def _real(v: Any) -> bool:
    """A finite real number (numpy scalars included), not a bool or a string."""
    import math
    import numbers

    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


__all__ = [
    "BatchLoss",
    "Analytic",
    "RobustAggregate",
    "Aggregation",
    "TrimmedMean",
    "Median",
    "ClippedMean",
    "AntitheticSmoothing",
]


@dataclasses.dataclass(frozen=True)
class BatchLoss:
    """The losses of one training draw, as functions of the trainable parameters."""

    problem: Any
    static: Any
    x0: Any
    plants: Any

    def params(self, trainable: Any) -> Any:
        return combine(trainable, self.static)

    def smooth(self, trainable: Any) -> jax.Array:
        """The problem's smooth loss (its aggregation) on the draw."""
        return self.problem.loss(self.params(trainable), self.x0, self.plants)

    def hard(self, trainable: Any) -> jax.Array:
        """The same loss with the hard controller: the true objective, not differentiable."""
        p = self.problem
        traj = p.rollouts(p.family.build(self.params(trainable), False), self.x0, plants=self.plants)
        return p.objective.reduce(p.objective.per_trajectory(traj, False))

    def per_trajectory(self, trainable: Any) -> tuple[jax.Array, Any]:
        """``(costs (B,), gradients)``: each trajectory's smooth cost and its own gradient (leading axis B)."""
        p = self.problem

        def one(t, x0, plant):
            traj = p.rollout_one(p.family.build(self.params(t), True), x0, plant, checkpoint=True)
            return p.objective.per_trajectory(jax.tree.map(lambda a: a[None], traj), True)[0]

        plant_axes = None if self.plants is None else jax.tree.map(lambda a: 0 if jnp.ndim(a) else None, self.plants)
        return jax.vmap(jax.value_and_grad(one), in_axes=(None, 0, plant_axes))(trainable, self.x0, self.plants)


@dataclasses.dataclass(frozen=True)
class Analytic:
    """Reverse-mode gradient of the smooth batch loss (checkpointed rollouts)."""

    name: str = "analytic"

    def __call__(self, batch: BatchLoss, trainable: Any, key: jax.Array) -> tuple[jax.Array, Any]:
        return jax.value_and_grad(batch.smooth)(trainable)

    def rollouts(self, batch_size: int) -> int:
        return batch_size


def _trimmed_mean_check(owner: str, fraction: Any) -> Any:
    """``fraction`` checked (a real number in [0, 0.5)) and made a Python float, so every value shares one program."""
    if is_traced(fraction):  # inside a transform: cannot be inspected
        return fraction
    if not _real(fraction) or not 0 <= fraction < 0.5:
        raise ValueError(f"{owner}.fraction must be a number in [0, 0.5), got {fraction!r}")
    return float(fraction)


def _clip_factor_check(owner: str, field: str, factor: Any) -> Any:
    """``factor`` checked (a real number > 0) and made a Python float."""
    if is_traced(factor):
        return factor
    if not _real(factor) or not factor > 0:
        raise ValueError(f"{owner}.{field} must be a number > 0, got {factor!r}")
    return float(factor)


class Aggregation(Protocol):
    """What :class:`RobustAggregate` combines per-trajectory gradients with.

    Any callable ``aggregation(gradients) -> gradient`` where ``gradients``
    is a pytree whose every leaf has a leading batch axis ``B`` (shape
    ``(B, *shape)``: trajectory ``i``'s gradient is ``leaf[i]``) and the
    result has the same structure with that axis removed (shape
    ``(*shape)``). It runs inside ``jit``: it must be written in ``jax.numpy``.
    A pytree aggregation (a frozen dataclass registered with
    :func:`pendjax._pytree.register_fields`) has its numbers traced, so
    changing them compiles nothing new; a plain function is part of the
    program's key.
    """

    def __call__(self, gradients: Any) -> Any: ...


@register_fields
@dataclasses.dataclass(frozen=True)
class TrimmedMean:
    """Coordinate-wise mean without the ``k = ⌊fraction · B⌋`` largest and ``k`` smallest values.

    As ``scipy.stats.trim_mean(gradients, fraction, axis=0)`` per leaf.
    ``fraction = 0`` is the plain mean.

    Parameters
    ----------
    fraction : float
        Share cut from each end, in ``[0, 0.5)``; a pytree leaf (traced), so
        runs that differ only in it share one compiled program. ``k`` is
        computed in the dtype of ``fraction`` inside the program (float64
        with x64 enabled, where it equals Python's ``int(fraction * B)``).
    """

    fraction: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "fraction", _trimmed_mean_check(type(self).__name__, self.fraction))

    def __call__(self, gradients: Any) -> Any:
        """Aggregate ``gradients`` (leaves ``(B, *shape)``) to one gradient (leaves ``(*shape)``)."""
        return jax.tree.map(self._leaf, gradients)

    def _leaf(self, g: jax.Array) -> jax.Array:
        b = g.shape[0]
        # The fraction is traced, so k is too: mask the sorted values instead of slicing them.
        k = jnp.floor(self.fraction * b).astype(jnp.int32)
        s = jnp.sort(g, axis=0)
        i = jnp.reshape(jnp.arange(b), (b,) + (1,) * (g.ndim - 1))
        kept = (i >= k) & (i < b - k)
        return jnp.sum(jnp.where(kept, s, 0), axis=0) / (b - 2 * k).astype(s.dtype)


@register_fields
@dataclasses.dataclass(frozen=True)
class Median:
    """Coordinate-wise median over the batch axis (``jnp.median(leaf, axis=0)`` per leaf)."""

    def __call__(self, gradients: Any) -> Any:
        """Aggregate ``gradients`` (leaves ``(B, *shape)``) to one gradient (leaves ``(*shape)``)."""
        return jax.tree.map(lambda g: jnp.median(g, axis=0), gradients)


@register_fields
@dataclasses.dataclass(frozen=True)
class ClippedMean:
    """Each trajectory's gradient scaled down to at most ``factor`` times the median norm, then the mean.

    The norm is trajectory ``i``'s global norm over all leaves; the median is
    over the finite norms (a non-finite gradient is left for the tuning
    loop to reject). Gradients within the limit are kept as they are.

    Parameters
    ----------
    factor : float
        The limit as a multiple of the median norm, ``> 0``; a pytree leaf
        (traced), so runs that differ only in it share one compiled program.
    """

    factor: float = 3.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "factor", _clip_factor_check(type(self).__name__, "factor", self.factor))

    def __call__(self, gradients: Any) -> Any:
        """Aggregate ``gradients`` (leaves ``(B, *shape)``) to one gradient (leaves ``(*shape)``)."""
        leaves, treedef = jax.tree.flatten(gradients)
        if not leaves:
            return gradients
        norms = jnp.sqrt(sum(jnp.sum(jnp.reshape(g, (g.shape[0], -1)) ** 2, axis=1) for g in leaves))
        finite = jnp.isfinite(norms)
        limit = self.factor * jnp.median(jnp.where(finite, norms, jnp.inf))
        scale = jnp.where(norms > limit, limit / norms, 1.0)
        out = [jnp.mean(g * jnp.reshape(scale, (-1,) + (1,) * (g.ndim - 1)), axis=0) for g in leaves]
        return jax.tree.unflatten(treedef, out)


_METHODS = ("trimmed", "median", "clip")


@register_fields(meta=("name",))
@dataclasses.dataclass(frozen=True)
class RobustAggregate:
    """Per-trajectory gradients, combined robustly (the loss reported is the mean per-trajectory cost).

    Each trajectory of the step's draw gets its own gradient (leading axis
    ``B`` on every leaf), and ``aggregation`` combines them into the step's
    gradient, so that a few chaotic rollouts (a swing-up that just fails to
    catch) cannot dominate it. For objectives that aggregate by the mean;
    CVaR and soft-max weight trajectories by design and are left to
    :class:`Analytic`.

    Parameters
    ----------
    aggregation : Aggregation, optional
        :class:`TrimmedMean` (the default, ``TrimmedMean(0.1)``),
        :class:`Median`, :class:`ClippedMean`, or any callable
        ``(gradients with leaves (B, *shape)) -> gradient with leaves
        (*shape)``. Its numbers are pytree leaves: two estimators that
        differ only in them share one compiled training program.
    method, fraction, clip_factor : optional
        The older spelling, kept for compatibility:
        ``RobustAggregate("trimmed", fraction=0.1)`` is
        ``RobustAggregate(TrimmedMean(0.1))``, ``"median"`` is
        :class:`Median` and ``"clip"`` with ``clip_factor`` is
        :class:`ClippedMean`. The name may be given as ``method=`` or in
        place of ``aggregation``; it is turned into the object once, here.
    name : str
        Label in reports.

    Raises
    ------
    ValueError
        For an unknown method name, a ``fraction`` outside ``[0, 0.5)``, a
        ``clip_factor`` that is not positive, an ``aggregation`` that is not
        callable, or an aggregation object given together with the older
        arguments.
    """

    aggregation: Aggregation | str | None = None
    method: dataclasses.InitVar[str | None] = None
    fraction: dataclasses.InitVar[float | None] = None
    clip_factor: dataclasses.InitVar[float | None] = None
    name: str = "robust"

    def __post_init__(self, method: str | None, fraction: float | None, clip_factor: float | None) -> None:
        aggregation = self.aggregation
        if isinstance(aggregation, str):
            if method is not None:
                raise ValueError(
                    f"RobustAggregate: aggregation={aggregation!r} and method={method!r} both name the "
                    "method; give one (preferably an aggregation object: TrimmedMean, Median, ClippedMean)"
                )
            if aggregation not in _METHODS:
                raise ValueError(
                    "RobustAggregate.aggregation must be an aggregation (TrimmedMean(...), Median(), "
                    f"ClippedMean(...) or a callable) or one of the names 'trimmed', 'median', 'clip', "
                    f"got {aggregation!r}"
                )
            method, aggregation = aggregation, None
        if aggregation is not None:
            if not callable(aggregation):
                raise ValueError(
                    "RobustAggregate.aggregation must be a callable (TrimmedMean(...), Median(), "
                    f"ClippedMean(...) or a function of the per-trajectory gradients), got {aggregation!r}"
                )
            given = [
                n
                for n, v in (("method", method), ("fraction", fraction), ("clip_factor", clip_factor))
                if v is not None
            ]
            if given:
                raise ValueError(
                    f"RobustAggregate: {', '.join(given)} cannot be given with an aggregation object "
                    f"({aggregation!r}); set its numbers on the object"
                )
        else:
            method = "trimmed" if method is None else method
            if method not in _METHODS:
                raise ValueError(f"RobustAggregate.method must be 'trimmed', 'median' or 'clip', got {method!r}")
            # Both numbers are checked whatever the method, as before the aggregation objects.
            fraction = _trimmed_mean_check("RobustAggregate", 0.1 if fraction is None else fraction)
            clip_factor = _clip_factor_check(
                "RobustAggregate", "clip_factor", 3.0 if clip_factor is None else clip_factor
            )
            if method == "trimmed":
                aggregation = TrimmedMean(fraction)
            elif method == "median":
                aggregation = Median()
            else:
                aggregation = ClippedMean(clip_factor)
        object.__setattr__(self, "aggregation", aggregation)

    def __call__(self, batch: BatchLoss, trainable: Any, key: jax.Array) -> tuple[jax.Array, Any]:
        costs, grads = batch.per_trajectory(trainable)
        return jnp.mean(costs), cast(Callable[[Any], Any], self.aggregation)(grads)

    def rollouts(self, batch_size: int) -> int:
        return batch_size


@dataclasses.dataclass(frozen=True)
class AntitheticSmoothing:
    r"""Zeroth-order gradient of the Gaussian-smoothed loss, from antithetic pairs.

    ``g = (1 / 2σN) Σ_i (L(θ + σ ε_i) - L(θ - σ ε_i)) ε_i`` with ``ε_i``
    standard normal over all trainable parameters (the directions change
    every step). ``hard=True`` evaluates the hard closed loop, so it needs
    no smooth surrogate at all (the smooth one is still used for ``loss``'s
    value when ``hard=False``). One step costs ``2 N`` batch rollouts.
    """

    sigma: float = 0.05
    directions: int = 8
    hard: bool = True
    name: str = "zeroth order"

    def __post_init__(self) -> None:
        if not _real(self.sigma) or not self.sigma > 0:
            raise ValueError(f"AntitheticSmoothing.sigma must be a number > 0, got {self.sigma!r}")
        if isinstance(self.directions, bool) or not isinstance(self.directions, int) or self.directions < 1:
            raise ValueError(f"AntitheticSmoothing.directions must be an integer >= 1, got {self.directions!r}")

    def __call__(self, batch: BatchLoss, trainable: Any, key: jax.Array) -> tuple[jax.Array, Any]:
        loss_fn: Callable = batch.hard if self.hard else batch.smooth
        leaves, treedef = jax.tree.flatten(trainable)
        keys = jax.random.split(key, len(leaves))
        eps = [jax.random.normal(k, (self.directions,) + l.shape, l.dtype) for k, l in zip(keys, leaves)]

        def shifted(sign):
            def f(*e):
                return loss_fn(treedef.unflatten([l + sign * self.sigma * ei for l, ei in zip(leaves, e)]))

            return jax.lax.map(lambda e: f(*e), eps)

        up, down = shifted(1.0), shifted(-1.0)
        diff = (up - down) / (2.0 * self.sigma)
        grads = [jnp.mean(jnp.reshape(diff, (-1,) + (1,) * (e.ndim - 1)) * e, axis=0) for e in eps]
        return 0.5 * jnp.mean(up + down), jax.tree.unflatten(treedef, grads)

    def rollouts(self, batch_size: int) -> int:
        return 2 * self.directions * batch_size
