"""A control policy given as any function of the state: a hand-written law or a neural network."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass
from ..actuators import Saturation
from .base import Controller

__all__ = ["Policy"]


@pytree_dataclass
class Policy(Controller):
    """``u = sat(fn(params, x))`` or ``sat(fn(x))``: static state feedback by any function, (n,) -> (m,) or ().

    Two ways to hold the parameters:

    * ``Policy(fn, params)``: ``fn`` a plain function (static: part of the
      compilation key, so define it once, not as a fresh lambda per call)
      and ``params`` any pytree of arrays (traced, differentiable);
    * ``Policy(module)``: a callable pytree whose array leaves are the
      parameters, such as an ``equinox.nn.MLP``; its non-array leaves
      (activation functions) are static by pendjax's filter semantics.

    Either passes through ``simulate``, ``simulate_batch``, the robustness
    layer and ``tune`` as it is.

    Parameters
    ----------
    fn : callable
        ``fn(params, x)`` when ``params`` is given, else ``fn(x)``.
    params : pytree, optional
        The parameters of ``fn``.
    saturation : Saturation, optional
        Actuator limit applied to the output.
    """

    fn: Any
    params: Any = None
    saturation: Saturation | None = None

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
        u = self.fn(x) if self.params is None else self.fn(self.params, x)
        u = jnp.reshape(jnp.asarray(u), (-1,))
        return u if self.saturation is None else self.saturation(u)
