"""Linear state feedback ``u = sat(-K (x - x_ref(t)))``."""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass
from ..actuators import Saturation
from ..fastmath import matvec
from .base import Controller

__all__ = ["StateFeedback"]


@pytree_dataclass
class StateFeedback(Controller):
    """State feedback ``u = sat(-K (x - x_ref(t)))``, python-control's sign.

    Parameters
    ----------
    K : array, shape (m, n) or (n,)
        Gain; a vector is a single-input gain.
    x_ref : array (n,) or signal, optional
        Set point, constant or a function of time such as
        :class:`~pendjax.signals.Step` (default: the origin, upright at rest).
    saturation : Saturation, optional
        Actuator limit applied to ``u`` (default: none).
    """

    K: jax.Array
    x_ref: Optional[object] = None
    saturation: Optional[Saturation] = None

    def output(self, t, x, z):
        K = jnp.atleast_2d(self.K)
        if self.x_ref is None:
            e = x
        elif callable(self.x_ref):
            e = x - self.x_ref(t)
        else:
            e = x - self.x_ref
        u = -matvec(K, e)
        return u if self.saturation is None else self.saturation(u)

    @property
    def elementwise(self) -> bool:
        return self.x_ref is None and jnp.ndim(self.K) <= 2

    def check(self):
        """Validate shapes and values at the Python boundary; return ``self``."""
        K = jnp.atleast_2d(jnp.asarray(self.K))
        if K.ndim != 2:
            raise ValueError(f"StateFeedback.K must be (m, n), got shape {K.shape}")
        return super().check()
