"""A control policy given as any function of the state: a hand-written law or a neural network."""

from __future__ import annotations

from typing import Any, Optional

import jax.numpy as jnp

from .._pytree import pytree_dataclass
from ..actuators import Saturation
from .base import Controller

__all__ = ["Policy"]


@pytree_dataclass
class Policy(Controller):
    """``u = sat(fn(x))``: static state feedback by any function ``fn``, shape (n,) -> (m,) or ().

    ``fn`` may be a plain function (then it is static: part of the
    compilation key) or a callable pytree whose array leaves are parameters,
    such as an ``equinox.nn.MLP``; its non-array leaves (activation
    functions) are static by pendjax's filter semantics, so it passes
    through ``simulate``, ``simulate_batch``, the robustness layer and
    ``tune`` as it is.

    Parameters
    ----------
    fn : callable
        The policy, state to input.
    saturation : Saturation, optional
        Actuator limit applied to ``fn(x)``.
    """

    fn: Any
    saturation: Optional[Saturation] = None

    def output(self, t, x, z):
        u = jnp.reshape(jnp.asarray(self.fn(x)), (-1,))
        return u if self.saturation is None else self.saturation(u)
