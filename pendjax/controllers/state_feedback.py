"""Linear state feedback ``u = sat(-K (x - x_ref))``."""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass
from ..actuators import Saturation
from .base import Controller

__all__ = ["StateFeedback"]


@pytree_dataclass
class StateFeedback(Controller):
    """State feedback ``u = sat(-K (x - x_ref))``, python-control's sign.

    Parameters
    ----------
    K : array, shape (m, n) or (n,)
        Gain; a vector is a single-input gain.
    x_ref : array, shape (n,), optional
        Constant set point (default: the origin, upright at rest).
    saturation : Saturation, optional
        Actuator limit applied to ``u`` (default: none).
    """

    K: jax.Array
    x_ref: Optional[jax.Array] = None
    saturation: Optional[Saturation] = None

    def output(self, t, x, z):
        K = jnp.atleast_2d(self.K)
        e = x if self.x_ref is None else x - self.x_ref
        u = -K @ e
        return u if self.saturation is None else self.saturation(u)
