"""Linear state feedback ``u = sat(-K (x - x_ref(t)))``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Self

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from .._pytree import is_traced, pytree_dataclass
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
    x_ref: ArrayLike | Callable[[Any], Any] | None = None
    saturation: Saturation | None = None

    def output(self, t: float | jax.Array, x: jax.Array, z: Any) -> jax.Array:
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

    def check(self) -> Self:
        """Validate shapes and values at the Python boundary (a finite, real gain); return ``self``."""
        check_gain(self.K, "StateFeedback.K")
        if self.x_ref is not None and not callable(self.x_ref) and not is_traced(self.x_ref):
            try:
                ref = np.asarray(self.x_ref, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(
                    f"StateFeedback.x_ref must be a state (array) or a signal, got {type(self.x_ref).__name__}"
                ) from None
            if not np.all(np.isfinite(ref)):
                raise ValueError(f"StateFeedback.x_ref must be finite, got {ref}")
        return super().check()


def check_gain(K: ArrayLike, name: str) -> None:
    """A gain is a real (m, n) or (n,) array, finite where its values can be seen."""
    if isinstance(K, jax.core.Tracer):
        if jnp.ndim(K) > 2:
            raise ValueError(f"{name} must be (m, n), got shape {jnp.shape(K)}")
        return
    try:
        arr = np.asarray(K)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real (m, n) array, got {type(K).__name__}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be a real (m, n) array, got dtype {arr.dtype}")
    if np.atleast_2d(arr).ndim != 2:
        raise ValueError(f"{name} must be (m, n), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
