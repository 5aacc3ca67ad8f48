"""The result of a rollout: times, states and inputs."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass

__all__ = ["Trajectory", "n_steps_for"]


@pytree_dataclass
class Trajectory:
    """A simulated closed-loop trajectory.

    Attributes
    ----------
    ts : array, shape (T+1,)
        Times in s, ``t0 + k dt``.
    xs : array, shape (T+1, n)
        States; ``xs[0]`` is the initial state.
    us : array, shape (T, m)
        Inputs applied over each step (for a continuous law: its value at
        the start of the step; for a sampled law: the held value).

    Batched rollouts add leading batch axes to each field.
    """

    ts: jax.Array
    xs: jax.Array
    us: jax.Array

    def is_finite(self) -> jax.Array:
        """True where the whole trajectory (states and inputs) is finite; reduces over time.

        Also the flag for values that could not be checked: inside ``jit``, a
        plant, controller or disturbance parameter outside its constraint (a
        negative mass) makes its rollout NaN.
        """
        return jnp.all(jnp.isfinite(self.xs), axis=(-2, -1)) & jnp.all(jnp.isfinite(self.us), axis=(-2, -1))

    @property
    def final_state(self) -> jax.Array:
        """``xs[..., -1, :]``."""
        return self.xs[..., -1, :]


def n_steps_for(duration: float, dt: float) -> int:
    """Number of steps of size ``dt`` covering ``duration`` (rounded to the nearest, at least 1)."""
    return max(1, int(round(duration / dt)))
