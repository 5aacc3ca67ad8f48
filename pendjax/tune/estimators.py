"""Gradient estimators for the tuning loop: the analytic gradient, robust aggregations, zeroth order.

An estimator is any callable ``estimator(batch, trainable, key) -> (loss,
gradient)`` with a ``rollouts(batch_size) -> int`` method (what one step
costs, for comparisons on a rollout budget). ``batch`` is a
:class:`BatchLoss`: the step's smooth batch loss, its per-trajectory costs
and gradients, and the hard batch loss, all for the step's draw.

* :class:`Analytic`: reverse mode through the smooth rollouts (the default).
* :class:`RobustAggregate`: per-trajectory gradients combined by a trimmed
  mean, a coordinate-wise median or norm clipping, so that a few chaotic
  rollouts (a swing-up that just fails to catch) cannot dominate the step.
* :class:`AntitheticSmoothing`: a zeroth-order estimate of the gradient of
  the Gaussian-smoothed loss from ``2 N`` perturbed evaluations, on the
  smooth or on the hard closed loop; no derivative of the rollout at all.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from .._pytree import combine


def _real(v: Any) -> bool:
    """A finite real number (numpy scalars included), not a bool or a string."""
    import math
    import numbers

    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


__all__ = ["BatchLoss", "Analytic", "RobustAggregate", "AntitheticSmoothing"]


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


def _trimmed_mean(g, fraction):
    B = g.shape[0]
    k = int(fraction * B)
    s = jnp.sort(g, axis=0)
    return jnp.mean(s[k : B - k], axis=0)


@dataclasses.dataclass(frozen=True)
class RobustAggregate:
    """Per-trajectory gradients, combined robustly (the loss reported is the mean per-trajectory cost).

    ``method``: ``"trimmed"`` (coordinate-wise mean without the ``fraction``
    largest and smallest values), ``"median"`` (coordinate-wise median) or
    ``"clip"`` (each trajectory's gradient scaled down to at most
    ``clip_factor`` times the median norm, then the mean). For objectives
    that aggregate by the mean; CVaR and soft-max weight trajectories by
    design and are left to :class:`Analytic`.
    """

    method: str = "trimmed"
    fraction: float = 0.1
    clip_factor: float = 3.0
    name: str = "robust"

    def __post_init__(self) -> None:
        if self.method not in ("trimmed", "median", "clip"):
            raise ValueError(f"RobustAggregate.method must be 'trimmed', 'median' or 'clip', got {self.method!r}")
        if not _real(self.fraction) or not 0 <= self.fraction < 0.5:
            raise ValueError(f"RobustAggregate.fraction must be a number in [0, 0.5), got {self.fraction!r}")
        if not _real(self.clip_factor) or not self.clip_factor > 0:
            raise ValueError(f"RobustAggregate.clip_factor must be a number > 0, got {self.clip_factor!r}")

    def __call__(self, batch: BatchLoss, trainable: Any, key: jax.Array) -> tuple[jax.Array, Any]:
        costs, grads = batch.per_trajectory(trainable)
        leaves, treedef = jax.tree.flatten(grads)
        if self.method == "clip":
            norms = jnp.sqrt(sum(jnp.sum(jnp.reshape(l, (l.shape[0], -1)) ** 2, axis=1) for l in leaves))
            finite = jnp.isfinite(norms)
            limit = self.clip_factor * jnp.median(jnp.where(finite, norms, jnp.inf))
            scale = jnp.where(norms > limit, limit / norms, 1.0)
            out = [jnp.mean(l * jnp.reshape(scale, (-1,) + (1,) * (l.ndim - 1)), axis=0) for l in leaves]
        elif self.method == "median":
            out = [jnp.median(l, axis=0) for l in leaves]
        else:
            out = [_trimmed_mean(l, self.fraction) for l in leaves]
        return jnp.mean(costs), jax.tree.unflatten(treedef, out)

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
